"""Reading a TOML input file (scenario, sweep, calibration) into a mapping, with one
:class:`~swarmftc.errors.ScenarioError` for every way the file itself can be wrong: missing,
a directory or unreadable, not UTF-8 text, or not TOML. A syntax error names the line and
column, the dotted key written there (``team.spread``, ``faults[1].robot``) and the line as
written, so that the message points at what to edit."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from .errors import ScenarioError

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib  # type: ignore[no-redef]

TOML_SYNTAX = ("TOML syntax (https://toml.io): 'key = value' lines under '[table]' or "
               "'[[array]]' headers, strings in quotes, arrays in brackets")

_AT = re.compile(r"\s*\(at (?:line (\d+), column (\d+)|end of document)\)\s*$")
_KEY_PART = re.compile(r'\s*"[^"]*"|\s*\'[^\']*\'|[^.]+')
_HEADER = re.compile(r"^\s*(\[\[?)\s*([^\]]+?)\s*\]\]?\s*(?:#.*)?$")


def read_toml(path: str | Path, kind: str, *, source: str | None = None,
              key: str = "<file>", value: Any = None) -> dict[str, Any]:
    """The mapping in the TOML file ``path``.

    ``kind`` names the file for messages ("scenario TOML file"). By default an error is
    about the file itself (``source`` is the path, ``key`` is ``'<file>'``); a file named
    by another file's key passes that file as ``source``, the key and its ``value``.
    Raises :class:`ScenarioError` (never ``OSError``, ``UnicodeDecodeError`` or
    ``TOMLDecodeError``).
    """
    path = Path(path)
    where = str(path)
    source = where if source is None else source
    value = where if value is None else value
    about = "" if source == where else f"{where}: "
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ScenarioError(source, key, value, f"an existing {kind}",
                            f"{about}no such file") from None
    except IsADirectoryError:
        raise ScenarioError(source, key, value, f"a {kind} (not a directory)",
                            f"{about}is a directory") from None
    except OSError as exc:
        raise ScenarioError(source, key, value, f"a readable {kind}",
                            f"{about}{exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(source, key, value, f"a {kind} in UTF-8 text",
                            f"{about}not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
                            f"{exc.start})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        line, column, problem = syntax_error_position(text, str(exc))
        if source == where:
            shown_key, shown_value = dotted_key_at(text, line), _line(text, line)
        else:
            shown_key, shown_value = key, value
            problem = f"{where}, line {line}: {problem}" if line else f"{where}: {problem}"
        at = f" at line {line}, column {column}" if line and column else \
            (f" at line {line} (end of file)" if line else "")
        raise ScenarioError(source, shown_key, shown_value, TOML_SYNTAX,
                            f"not TOML{at}: {problem}") from None


def syntax_error_position(text: str, message: str) -> tuple[int, int, str]:
    """``(line, column, problem)`` of a ``tomllib`` error message; "end of document" is
    the last non-blank line with column 0, and an unplaced message gives line 0."""
    found = _AT.search(message)
    problem = message[:found.start()] if found else message
    if not found:
        return 0, 0, problem
    if found.group(1):
        return int(found.group(1)), int(found.group(2)), problem
    lines = text.splitlines()
    last = max((i + 1 for i, s in enumerate(lines) if s.strip()), default=0)
    return last, 0, problem


def dotted_key_at(text: str, line: int) -> str:
    """The dotted key written on 1-based ``line`` of TOML ``text``, with the tables above
    it (``team.spread``; the second ``[[faults]]`` table's ``robot`` is
    ``faults[1].robot``; quoted keys keep their quotes); ``'<line N>'`` where the line has
    no key."""
    lines = text.splitlines()
    if not 1 <= line <= len(lines):
        return f"<line {line}>"
    table, counts = "", {}
    for raw in lines[:line - 1]:
        header = _HEADER.match(raw)
        if header:
            table = _table_name(header, counts)
    here = lines[line - 1]
    header = _HEADER.match(here)
    if header:
        return _table_name(header, dict(counts))
    name = here.split("=", 1)[0].strip() if "=" in here else ""
    if not name or name.startswith("#"):
        return f"<line {line}>"
    name = ".".join(part.strip() for part in _KEY_PART.findall(name))   # quotes kept
    return f"{table}.{name}" if table else name


def _table_name(header: re.Match, counts: dict[str, int]) -> str:
    name = ".".join(part.strip() for part in _KEY_PART.findall(header.group(2)))
    if header.group(1) == "[[":
        counts[name] = counts.get(name, -1) + 1
        return f"{name}[{counts[name]}]"
    return name


def _line(text: str, line: int) -> str:
    lines = text.splitlines()
    return lines[line - 1].strip() if 1 <= line <= len(lines) else ""

"""Reference pages generated from the code, so they cannot drift: every command and option
of the CLI (from the click commands typer builds) and every key of a scenario file (from
the pydantic schema, with each key's meaning from the hand-written table of
``docs/howto/scenarios.md``). ``make docs`` writes them before the site is built."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any


def _click_app():
    import typer

    from .cli import app

    return typer.main.get_command(app)


def _is_option(p) -> bool:
    return hasattr(p, "is_flag")   # typer's own click: duck-typed, not isinstance


def cli_commands() -> dict[str, list[str]]:
    """Command name -> its option and argument names (``--out``, ``SCENARIO``)."""
    out = {}
    for name, cmd in sorted(_click_app().commands.items()):
        names = []
        for p in cmd.params:
            if _is_option(p):
                names += [o for o in [*p.opts, *p.secondary_opts] if o.startswith("--")]
            else:
                names.append(p.metavar or p.name.upper())
        out[name] = names
    return out


def cli_reference() -> str:
    """The CLI reference page (Markdown)."""
    lines = ["# Command line", "",
             "Generated from the commands themselves (`swarmftc COMMAND --help` prints the "
             "same). Input errors exit with status 2 and one line naming the file, key, "
             "value and what is valid; a runtime process that gives up exits with 4.", ""]
    for name, cmd in sorted(_click_app().commands.items()):
        if cmd.hidden:
            continue
        lines += [f"## `swarmftc {name}`", "", (cmd.help or "").strip().replace("\n", " "),
                  "", "| option | default | what |", "|---|---|---|"]
        for p in cmd.params:
            if p.hidden:
                continue
            if _is_option(p):
                opts = ", ".join(f"`{o}`" for o in [*p.opts, *p.secondary_opts])
                default = ("required" if p.required else "flag" if p.is_flag and
                           not p.secondary_opts else "" if p.default in (None, ()) else
                           f"`{getattr(p.default, 'value', p.default)}`")
            else:
                opts = f"`{p.metavar or p.name.upper()}`"
                default = "required" if p.required else ""
            text = (p.help or "").replace("|", "\\|").replace("\n", " ")
            lines.append(f"| {opts} | {default} | {text} |")
        lines.append("")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------ scenario keys
def scenario_keys() -> list[dict[str, Any]]:
    """Every key of a scenario file: ``key`` (dotted, ``faults[].value``), ``type``,
    ``default``, ``required``, ``constraints``, ``variant`` (the ``kind`` that has it)."""
    from .scenario import Scenario

    schema = Scenario.model_json_schema()
    defs = schema.get("$defs", {})
    rows: list[dict[str, Any]] = []

    def resolve(node):
        while "$ref" in node:
            node = defs[node["$ref"].split("/")[-1]]
        return node

    def variants(node) -> list[dict]:
        node = resolve(node)
        for key in ("oneOf", "anyOf"):
            if key in node:
                out = []
                for v in node[key]:
                    out += variants(v)
                return out
        return [node]

    def walk(obj, prefix: str, variant: str = "") -> None:
        required = set(obj.get("required", []))
        for name, prop in obj.get("properties", {}).items():
            if prefix == "" and name == "source":
                continue
            key = f"{prefix}{name}"
            objects = [v for v in variants(prop) if v.get("type") == "object"
                       and "properties" in v]
            items = resolve(prop.get("items", {})) if prop.get("type") == "array" else {}
            item_objects = [v for v in variants(items) if v.get("type") == "object"
                            and "properties" in v] if items else []
            if objects:
                for v in objects:
                    kind = v["properties"].get("kind", {}).get("const", "")
                    walk(v, f"{key}.", kind or variant)
                continue
            if item_objects:
                for v in item_objects:
                    kind = v["properties"].get("kind", {}).get("const", "")
                    walk(v, f"{key}[].", kind or variant)
                continue
            rows.append({"key": key, "type": _schema_type(prop, resolve),
                         "default": prop.get("default", None), "required": name in required,
                         "constraints": _constraints(prop), "variant": variant})

    walk(schema, "")
    return rows


def _schema_type(prop: dict, resolve) -> str:
    if "const" in prop:
        return f'`"{prop["const"]}"`'
    if "enum" in prop:
        return " \\| ".join(f'`"{v}"`' if isinstance(v, str) else f"`{v}`"
                            for v in prop["enum"])
    for key in ("anyOf", "oneOf"):
        if key in prop:
            return " or ".join(dict.fromkeys(_schema_type(resolve(p), resolve)
                                             for p in prop[key]))
    t = prop.get("type")
    if t == "array":
        return f"list of {_schema_type(resolve(prop.get('items', {})), resolve)}"
    if t == "object":
        extra = prop.get("additionalProperties")
        return "table" if not isinstance(extra, dict) else \
            f"table of {_schema_type(resolve(extra), resolve)}"
    return {"number": "number", "integer": "integer", "string": "string",
            "boolean": "boolean", "null": "none"}.get(t, "any")


def _constraints(prop: dict) -> str:
    marks = {"exclusiveMinimum": "> {}", "minimum": ">= {}", "exclusiveMaximum": "< {}",
             "maximum": "<= {}", "minItems": "at least {} items", "maxItems": "at most {} items"}
    out = [fmt.format(prop[k]) for k, fmt in marks.items() if k in prop]
    for key in ("anyOf", "oneOf"):
        for p in prop.get(key, []):
            out += [fmt.format(p[k]) for k, fmt in marks.items() if k in p]
    return ", ".join(dict.fromkeys(out))


def _meanings(table_md: str) -> dict[str, str]:
    """``key`` -> meaning from the hand-written table's rows ``| `key`, `key2` | type |
    meaning |``."""
    out = {}
    for row in table_md.splitlines():
        m = re.match(r"\|([^|]*)\|[^|]*\|\s*(.*)\|\s*$", row)
        if m:
            for key in re.findall(r"`([^`]+)`", m.group(1)):
                out[key] = m.group(2).strip()
    return out


def documented(key: str, meanings: dict[str, str]) -> str | None:
    """The hand-written meaning of a schema key: the row of the key itself, else of the
    nearest enclosing key (``faults[].value`` -> ``[[faults]]``, ``mission.centroid.radius``
    -> ``mission.centroid``)."""
    bare = key.replace("[]", "")
    while bare:
        for k in (bare, f"[[{bare}]]"):
            if k in meanings:
                return meanings[k]
        bare = bare.rsplit(".", 1)[0] if "." in bare else ""
    return None


def scenario_reference(table_md: str) -> str:
    """The scenario key reference page (Markdown), from the schema and ``table_md``."""
    meanings = _meanings(table_md)
    lines = ["# Scenario keys", "",
             "Generated from the scenario schema (`swarmftc.Scenario`): every key a scenario "
             "file may have, its type, default and bounds; the meanings come from "
             "[Scenario files](../howto/scenarios.md). Unknown keys are rejected.", "",
             "| key | for | type | default | bounds | meaning |", "|---|---|---|---|---|---|"]
    for r in scenario_keys():
        default = "required" if r["required"] else ("" if r["default"] is None
                                                    else f"`{r['default']}`")
        meaning = (documented(r["key"], meanings) or "").replace("\n", " ")
        variant = f'`{r["variant"]}`' if r["variant"] else ""
        lines.append(f"| `{r['key']}` | {variant} | {r['type']} | {default} | "
                     f"{r['constraints']} | {meaning} |")
    return "\n".join(lines) + "\n"


def benchmarks_reference(bench_dir: str | Path) -> str:
    """How each benchmark runs and what it prints: every ``benchmarks/*.py``'s docstring."""
    import ast

    lines = ["# How the benchmarks run", "",
             "Generated from each script's own description (`benchmarks/`). Speed and "
             "memory targets live there, never in timed unit tests: every script prints "
             "ratios measured side by side in one run, so that the machine's load affects "
             "both sides. What they measured on the development machine, dated: "
             "[Performance and reliability](../performance.md).", ""]
    for path in sorted(Path(bench_dir).glob("*.py")):
        doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
        lines += [f"## `benchmarks/{path.name}`", ""]
        for para in doc.split("\n\n"):
            if para.startswith("    "):   # a command line
                lines += ["```", *[ln[4:] for ln in para.splitlines()], "```", ""]
            else:
                lines += [para, ""]
    return "\n".join(lines) + "\n"


def write_reference(docs: str | Path) -> list[Path]:
    """Write ``reference/cli.md``, ``reference/scenario-keys.md`` and
    ``reference/benchmarks.md`` under ``docs``."""
    docs = Path(docs)
    out = docs / "reference"
    out.mkdir(parents=True, exist_ok=True)
    table = (docs / "howto" / "scenarios.md").read_text(encoding="utf-8")
    pages = {out / "cli.md": cli_reference(), out / "scenario-keys.md":
             scenario_reference(table),
             out / "benchmarks.md": benchmarks_reference(docs.parent / "benchmarks")}
    for path, text in pages.items():
        path.write_text(text, encoding="utf-8")
    return list(pages)


__all__ = ["benchmarks_reference", "cli_commands", "cli_reference", "scenario_keys",
           "scenario_reference", "write_reference"]

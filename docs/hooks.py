"""mkdocs hook: the reference pages generated from the code (swarmftc.reference) are
written before every build, so they cannot drift from the commands and the schema."""

from pathlib import Path


def on_pre_build(config, **kwargs):
    from swarmftc.reference import write_reference

    write_reference(Path(config["docs_dir"]))

"""Issue 12, command-line defect 11 (texts): the config example passes the schema, the --help
texts are plain text and exit 0."""

import re
from pathlib import Path

import pytest
import yaml

from pilefit.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]


def test_config_example_keys_are_valid():
    """The commented ``fit:`` example of config/config.yaml passes the schema when uncommented."""
    import jsonschema

    text = (ROOT / "config" / "config.yaml").read_text()
    lines = text.splitlines()
    start = next(i for i, ln in enumerate(lines) if re.match(r"#\s*fit:", ln))
    block = [re.sub(r"#.*$", "", lines[start][1:]).rstrip()]
    for ln in lines[start + 1:]:
        m = re.match(r"#(\s{2,}\S.*)$", ln)
        if not m:
            break
        block.append(m.group(1))
    example = yaml.safe_load("\n".join(block))
    assert example["fit"], block
    conf = yaml.safe_load(text)
    conf.update(example)
    schema = yaml.safe_load((ROOT / "workflow" / "schemas" / "config.schema.yaml").read_text())
    jsonschema.validate(conf, schema)
    from pilefit.fit import resolve_options

    resolve_options(conf["preset"], example["fit"])


def _help_texts():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    yield "pilefit", parser.format_help()
    for name, p in sub.choices.items():
        yield name, p.format_help()


@pytest.mark.parametrize("name,text", list(_help_texts()))
def test_help_is_plain_text_without_internal_references(name, text):
    for bad in ("``", ":func:", ":mod:", ":class:", ":data:", ":meth:", "`", "SPEC", "../shared"):
        assert bad not in text, f"{name} --help shows {bad!r}"


def test_every_subcommand_help_exits_zero(capsys):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name in sub.choices:
        with pytest.raises(SystemExit) as done:
            main([name, "--help"])
        cap = capsys.readouterr()
        assert done.value.code == 0 and cap.err == "" and f"usage: pilefit {name}" in cap.out, name

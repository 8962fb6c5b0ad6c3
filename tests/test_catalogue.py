"""The README's block catalogue is generated from the blocks' docstrings and cannot drift."""

import inspect

import pytest

from palpate import blocks
from palpate import plants
from palpate.diagrams import catalogue as C


def test_the_readme_catalogue_is_the_generated_one():
    text = C.README.read_text()
    try:
        section = C.readme_section(text)
    except ValueError as exc:
        pytest.fail(str(exc))
    assert section == C.catalogue_markdown(), (
        "README.md's block catalogue is out of date: run `python -m palpate.diagrams.catalogue --write`")


def test_every_exported_block_has_a_row_with_its_docstring():
    table = C.catalogue_markdown()
    rows = table.strip().splitlines()[2:]
    names = [row.split("|")[1].strip().strip("`") for row in rows]
    assert len(names) == len(set(names))
    for pkg in (blocks, plants):
        for name in pkg.__all__:
            obj = getattr(pkg, name)
            if inspect.isclass(obj) and issubclass(obj, blocks.Block) and obj is not blocks.Block:
                assert name in names, name
                row = rows[names.index(name)]
                assert f"`from {pkg.__name__} import {name}`" in row
                first = " ".join(inspect.getdoc(obj).split("\n\n")[0].split())
                assert first.replace("|", "\\|") in row
    assert all(row.count("|") - row.count("\\|") == 5 for row in rows)


def test_rewriting_a_readme_replaces_only_the_section():
    readme = f"# title\n\nintro\n\n{C.START}\nstale table\n{C.END}\n\n## after\n"
    new = C.with_catalogue(readme)
    assert new.startswith("# title\n\nintro\n\n" + C.START + "\n| block |")
    assert new.endswith(C.END + "\n\n## after\n")
    assert C.readme_section(new) == C.catalogue_markdown()
    assert C.with_catalogue(new) == new
    with pytest.raises(ValueError, match="no catalogue section"):
        C.readme_section("# no markers\n")


def test_machine_and_every_new_block_are_listed_with_their_kind():
    kinds = {name: kind for name, kind, _, _ in C.rows()}
    assert kinds["Machine"] == kinds["StateMachine"] == "supervisory"
    expected = {"KalmanFilter": "estimation", "WhiteNoise": "sources", "BandLimitedNoise": "sources",
                "Switch": "routing", "RateLimiter": "nonlinear", "DeadZone": "nonlinear", "Quantizer": "nonlinear",
                "Relay": "nonlinear", "LookupTable": "lookup tables", "LookupTable2D": "lookup tables",
                "Delay": "filters", "Function": "custom"}
    for name, kind in expected.items():
        assert kinds[name] == kind, name
    assert "other" not in kinds.values()
    exported = [n for n in blocks.__all__ if inspect.isclass(getattr(blocks, n)) and n not in ("Block", "Port")
                and issubclass(getattr(blocks, n), blocks.Block)]
    assert set(exported) <= set(kinds)


def test_the_palpate_blocks_command_lists_and_filters(capsys):
    from palpate.diagrams.exploration.cli import main

    assert main(["blocks", "--kind", "estimation"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines][:2] == ["RLS", "KalmanFilter"]
    assert all(line.split()[1] == "estimation" for line in lines)
    assert main(["blocks", "--markdown"]) == 0
    assert capsys.readouterr().out == C.catalogue_markdown()
    assert main(["blocks", "--kind", "nope"]) == 2
    assert "matches no block; kinds:" in capsys.readouterr().err

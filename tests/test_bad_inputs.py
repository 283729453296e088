"""The malformed-input corpus (``tests/bad_inputs``): every file is refused before any run starts,
with a message naming the file, the key and what is allowed.

Each file says how to use it and what the message must contain in its first lines:
``# run: <profile> <controller set>`` (a parameter file given to ``hdd-bench run --params``) or
``# campaign`` (a campaign file), then ``# expect: <words> | <words> ...``.  Add a file to grow it.
"""
from pathlib import Path

import pytest

from hdd_bench.cli.commands import main

CORPUS = sorted((Path(__file__).parent / "bad_inputs").glob("*.yaml"))


def header(path: Path) -> tuple[list[str], list[str]]:
    lines = path.read_text().splitlines()
    how, expect = lines[0].lstrip("# ").split(), [w.strip() for w in lines[1].split(":", 1)[1].split("|")]
    return how, expect


def test_the_corpus_is_there():
    assert len(CORPUS) >= 30
    assert {header(p)[0][0] for p in CORPUS} == {"run:", "campaign"}


@pytest.mark.parametrize("path", CORPUS, ids=[p.stem for p in CORPUS])
def test_malformed_input_is_refused_before_anything_runs(path, tmp_path, capsys):
    how, expect = header(path)
    out = tmp_path / "out"
    if how[0] == "campaign":
        argv = ["campaign", str(path), "--out", str(out), "--quiet"]
    else:
        argv = ["run", "--profile", how[1], "--controllers", how[2], "--params", str(path), "--out", str(out)]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    assert path.name in err, f"the message does not name the file: {err}"
    for words in expect:
        assert words in err, f"{words!r} missing from: {err}"
    assert not out.exists() or not any(out.iterdir()), "something ran"

"""The documentation is the project's own and matches the code: every generated block is what
the code generates now, every path a file cites exists, nothing points outside the repository,
and the README opens with the two commands CI runs."""
import re
import subprocess
from pathlib import Path

from hdd_bench.reports.docs_gen import blocks_in, doc_files, generated_blocks, regenerate

ROOT = Path(__file__).resolve().parents[1]
TEXT_SUFFIXES = (".md", ".py", ".yaml", ".yml", ".toml", ".cfg", ".xml", ".txt", ".lock")
# a repository path: one of the top-level folders, then path characters, ending in a name
CITED = re.compile(r"(?<![\w/.~-])((?:docs|config|src|examples|tests|scripts|benchmarks|\.ci)/[\w./-]*\w)")
LINK = re.compile(r"\]\(([^)\s#]+)(?:#[^)]*)?\)")


def tracked_text_files():
    names = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    files = [ROOT / n for n in names if n.endswith(TEXT_SUFFIXES) or n in (".ci/run", "scripts/ensure-venv")]
    # files added in this working tree but not committed yet are documentation too
    files += [p for p in doc_files(ROOT) + [ROOT / "CHANGELOG.md"] if p.exists() and p not in files]
    return [f for f in files if f.exists()]


def test_every_generated_block_is_what_the_code_generates():
    generated = generated_blocks()
    seen = set()
    for path in doc_files(ROOT):
        text = path.read_text()
        seen.update(blocks_in(text))
        assert regenerate(text, generated) == text, f"{path.name} has drifted: run hdd-bench params --docs"
    assert seen == set(generated), f"generated blocks shown nowhere: {set(generated) - seen}"


def test_every_path_the_repository_cites_exists():
    missing = []
    for f in tracked_text_files():
        if f.name == "test_docs.py":       # it names a missing path on purpose, below
            continue
        text = f.read_text(errors="replace")
        for m in CITED.finditer(text):
            cited = m.group(1).rstrip(".")
            if not (ROOT / cited).exists():
                missing.append(f"{f.relative_to(ROOT)}: {cited}")
        if f.suffix == ".md":
            for m in LINK.finditer(text):
                target = m.group(1)
                if "://" in target or target.startswith("mailto:"):
                    continue
                if not (f.parent / target).exists():
                    missing.append(f"{f.relative_to(ROOT)}: link {target}")
    assert not missing, "\n".join(missing)


def test_the_path_check_would_catch_a_missing_file(tmp_path):
    # the check above must be able to fail: a made-up path is found by the same pattern
    assert CITED.findall("see docs/nothing-here.md and `config/drives/rigid_once.yaml`") == \
        ["docs/nothing-here.md", "config/drives/rigid_once.yaml"]
    assert not (ROOT / "docs/nothing-here.md").exists()


# a project document named on its own, as top-level documents are named (``README.md``,
# ``NOTES.md``); lower-case names are the bench's outputs (report.md) or docs/ paths, checked above
MD_NAME = re.compile(r"(?<![\w/.-])([A-Z][A-Z0-9_-]*\.md)\b")


def test_every_markdown_file_the_repository_names_is_in_it():
    """No file sends a reader to a document this checkout does not have (one kept beside the
    repository, say): every ``*.md`` name mentioned must be a file of the repository."""
    have = {p.name for p in ROOT.rglob("*.md") if ".venv" not in p.parts and "bags" not in p.parts}
    missing = sorted({f"{f.relative_to(ROOT)}: {m.group(1)}" for f in tracked_text_files()
                      if f.name != "test_docs.py"      # it names a missing one on purpose, below
                      for m in MD_NAME.finditer(f.read_text(errors="replace")) if m.group(1) not in have})
    assert not missing, "\n".join(missing)
    assert "../" + "shared" not in "".join(f.read_text(errors="replace") for f in tracked_text_files())


def test_the_markdown_name_check_would_catch_one_that_is_missing():
    assert MD_NAME.findall("the values are in NOTES.md, see also README.md") == ["NOTES.md", "README.md"]
    assert not list(ROOT.rglob("NOTES.md"))


def test_the_readme_opens_with_the_two_commands_and_ci_runs_the_second():
    readme = (ROOT / "README.md").read_text()
    block = readme.split("```bash\n", 1)[1].split("```", 1)[0].strip().splitlines()
    assert block == ["scripts/ensure-venv && .venv/bin/hdd-bench campaign config/campaigns/paper.yaml "
                     "--out bags/paper --resume",
                     "scripts/ensure-venv && .venv/bin/python -m pytest -q"]
    ci = (ROOT / ".ci" / "run").read_text()
    assert block[1] in ci


def test_the_readme_is_an_introduction_not_a_reference():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 175, len(lines)
    # and the length is not kept by joining lines: prose wraps as a reader's editor would show it
    prose, in_code = [], False
    for n, line in enumerate(lines, 1):
        in_code ^= line.startswith("```")
        if not in_code and not line.startswith(("|", "```", "<!--")) and len(line) > 110:
            prose.append(f"line {n}: {len(line)} characters")
    assert not prose, prose
    # the reference tables live in docs/
    assert not any(line.startswith("#### `") for line in lines)

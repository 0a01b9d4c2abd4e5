"""The README and docs/ say what the repository holds: links and anchors resolve, cited files
exist inside the repository, no issue numbers (a reader of the repository has no issues), and
the command line is the one the README describes."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
PACKAGES = ("model", "fmu_build", "controllers", "tcp_muscle", "benchmarks")
CITED = re.compile(r"`((?:\.\./|model/|fmu_build/|controllers/|tcp_muscle/|tests/|benchmarks/"
                   r"|docs/|\.ci/)[^`\s]*)`")
ISSUE = re.compile(r"\bissues? #?\d+|\(#\d+\)|\bissue #\d+", re.I)


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    s = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return s.replace(" ", "-")


def _anchors(md: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", md.read_text(), flags=re.S)
    return {_slug(m.group(1)) for m in re.finditer(r"^#{1,6}\s+(.*?)\s*$", text, re.M)}


def _prose(md: Path) -> str:
    return md.read_text()


@pytest.mark.parametrize("md", DOCS, ids=lambda p: p.name)
def test_links_and_anchors_resolve(md):
    bad = []
    for target in re.findall(r"\[[^\]]*\]\(([^)\s]+)\)", _prose(md)):
        if re.match(r"[a-z]+:", target):
            continue
        path, _, anchor = target.partition("#")
        dest = (md.parent / path).resolve() if path else md
        if not dest.exists() or ROOT not in (dest, *dest.parents):
            bad.append(f"{target}: no such file in the repository")
        elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
            bad.append(f"{target}: no heading with anchor #{anchor} in {dest.name}")
    assert not bad, bad


@pytest.mark.parametrize("md", DOCS, ids=lambda p: p.name)
def test_cited_files_exist_in_the_repository(md):
    bad = []
    for cited in CITED.findall(_prose(md)):
        path = re.split(r"::|:\d|#", cited)[0].rstrip(".,;:)")
        if any(c in path for c in "*<>{}"):
            continue
        if path.startswith("../"):
            # relative to something else (e.g. an FMU's resources/ folder) unless it names a
            # place outside the repository
            if path.startswith(("../shared", "../../")):
                bad.append(cited)
        elif not (ROOT / path).exists():
            bad.append(cited)
    assert not bad, f"{md.name} cites files that are not in the repository: {bad}"


@pytest.mark.parametrize("md", DOCS, ids=lambda p: p.name)
def test_docs_name_no_issue_numbers(md):
    hits = [m.group(0) for m in ISSUE.finditer(_prose(md))]
    assert not hits, f"{md.name}: {hits}"


def _docstrings(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            doc = ast.get_docstring(node)
            if doc:
                yield getattr(node, "name", path.name), doc


def test_docstrings_name_no_issue_numbers_and_no_paths_outside_the_repository():
    bad = []
    for pkg in PACKAGES:
        for py in sorted((ROOT / pkg).rglob("*.py")):
            for name, doc in _docstrings(py):
                for m in ISSUE.finditer(doc):
                    bad.append(f"{py.relative_to(ROOT)}:{name}: {m.group(0)!r}")
                for m in re.finditer(r"(?:\.\./|\bshared/)[\w./-]+", doc):
                    bad.append(f"{py.relative_to(ROOT)}:{name}: {m.group(0)!r}")
    assert not bad, bad


# --------------------------------------------------------------------------- the command line


def _subcommands():
    import argparse

    from tcp_muscle.cli import build_parser

    ap = build_parser()
    sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def test_readme_lists_every_command_and_which_take_no_preset():
    readme = (ROOT / "README.md").read_text()
    cmds = _subcommands()
    for name in cmds:
        assert f"`tcp-muscle {name}" in readme, f"README's command table lacks {name}"
    without = sorted(n for n, sp in cmds.items()
                     if "--preset" not in sp._option_string_actions)
    m = re.search(r"Every command except (.*?) takes `--preset NAME`", readme)
    assert m, "README must say which commands take --preset"
    named = sorted(re.findall(r"`(\S+?)`", m.group(1)))
    assert named == without
    for n in without:
        assert "--params" not in cmds[n]._option_string_actions, n


def test_preset_help_lists_every_preset_of_the_registry():
    from tcp_muscle.model import presets

    for name, sp in _subcommands().items():
        action = sp._option_string_actions.get("--preset")
        if action is None:
            continue
        for preset in presets.PRESETS:
            assert preset in action.help, (name, preset)


@pytest.mark.parametrize("md", DOCS, ids=lambda p: p.name)
def test_tests_called_xfail_in_the_docs_are_xfail(md):
    """A doc calling a test "(xfail)" is stale once the test passes unmarked."""
    sources = {py: py.read_text() for py in (ROOT / "tests").rglob("*.py")}
    for name in re.findall(r"`(test_\w+)`\s*\(xfail\)", _prose(md)):
        body = next((src.split(f"def {name}(", 1) for src in sources.values()
                     if f"def {name}(" in src), None)
        assert body is not None, f"{md.name} names a test that does not exist: {name}"
        before, after = body[0].rsplit("\n\n", 1)[-1], body[1].split("\ndef ", 1)[0]
        assert "xfail" in before + after, f"{md.name}: {name} is not marked xfail"


def _minimal(sp) -> list[str]:
    """Values for a command's required options, so that only the bad argument is wrong."""
    args = []
    for a in sp._actions:
        if a.required and not a.option_strings and a.dest != "help":   # a positional
            args.append("d.toml")
        elif a.required and a.option_strings:
            value = (a.choices[0] if a.choices else "1" if a.type in (int, float)
                     else "d.csv")
            args += [a.option_strings[0], str(value)]
    return args

CLI = ["-c", "import sys; from tcp_muscle.cli import main; sys.exit(main())"]


def _bad_argument_cases(name: str) -> list[tuple[list[str], str]]:
    """(arguments, the word the error must name): an unknown option, and (where the command
    takes one) an unknown preset."""
    minimal = _minimal(_subcommands()[name])
    cases = [([*minimal, "--no-such-option"], "--no-such-option")]
    if "--preset" in _subcommands()[name]._option_string_actions:
        cases.append(([*minimal, "--preset", "no_such_preset"], "no_such_preset"))
    return cases


def _assert_one_line_error(code: int, err: str, args: list[str], needle: str) -> None:
    assert code == 2, (args, err[-500:])
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0] and "Traceback" not in err, lines
    assert needle in lines[0], lines


@pytest.mark.parametrize("name", sorted(_subcommands()))
def test_every_command_gives_a_one_line_error_and_exit_2_on_bad_arguments(
        name, tmp_path, monkeypatch, capsys):
    """What the README promises for bad arguments, for every command: an unknown option, and
    (where the command takes one) an unknown preset. In this process (``main``, as the
    ``tcp-muscle`` script calls it: an exception it lets through fails the test);
    :func:`test_a_bad_argument_in_a_subprocess_gives_one_line` checks the process itself."""
    from tcp_muscle.cli import main

    monkeypatch.chdir(tmp_path)
    for args, needle in _bad_argument_cases(name):
        capsys.readouterr()
        try:
            code = main([name, *args])
        except SystemExit as e:                      # argparse's errors
            code = e.code
        captured = capsys.readouterr()
        assert captured.out == "", (args, captured.out[-500:])
        _assert_one_line_error(code, captured.err, args, needle)
    assert not [p for p in tmp_path.iterdir()], "nothing may be written on bad arguments"


@pytest.mark.parametrize("name", ["equilibrium"])
def test_a_bad_argument_in_a_subprocess_gives_one_line(name, tmp_path):
    """The same as a separate process: nothing else (no warning at import) reaches stderr."""
    import subprocess
    import sys

    for args, needle in _bad_argument_cases(name):
        r = subprocess.run([sys.executable, *CLI, name, *args], capture_output=True,
                           text=True, cwd=tmp_path)
        _assert_one_line_error(r.returncode, r.stderr, args, needle)
    assert not [p for p in tmp_path.iterdir()], "nothing may be written on bad arguments"


def _resolves(dotted: str) -> bool:
    import importlib

    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for name in parts[i:]:
            if not hasattr(obj, name):
                return False
            obj = getattr(obj, name)
        return True
    return False


@pytest.mark.parametrize("md", DOCS, ids=lambda p: p.name)
def test_cited_modules_and_names_exist(md):
    """Every ``tcp_muscle.x.y`` the docs name is a module or a name in one."""
    cited = set(re.findall(r"`(tcp_muscle(?:\.\w+)+)", _prose(md)))
    bad = sorted(c for c in cited if not _resolves(c))
    assert not bad, f"{md.name} names what does not exist: {bad}"

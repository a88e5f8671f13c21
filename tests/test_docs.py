"""The documentation is tested (as Stable-Baselines3 tests its docs): README.md and docs/*.md.

Conventions, for whoever writes these pages:

* **Links.** Every relative link ``[text](path)`` / ``![alt](path)`` outside code must point to an existing file
  or folder (relative to the Markdown file), and a ``#anchor`` must name a heading of its target page (GitHub's
  heading slugs). RESULTS.md and BENCHMARKS.md are checked too, since the pages link into them.
* **Python blocks.** Every fenced ``python`` block runs, unless the line just before its opening fence is one of
  these HTML comments (invisible on GitHub)::

      <!-- skip: why -->   never run (needs inputs the page does not define, trains for hours, ...)
      <!-- slow: why -->   run only by the slow test (``pytest -m slow``): blocks that take minutes

  The runnable blocks of all pages run in ONE subprocess (so torch is imported once), each block in a fresh
  namespace and a fresh temporary working directory, under a time limit of :data:`BLOCK_LIMIT_S` seconds (slow
  blocks: :data:`SLOW_LIMIT_S`); a failure names the page and the line of the block. Keep runnable blocks to a
  few seconds. Every block, skipped or not, must at least compile.
* **Shell commands.** In fenced ``bash`` blocks, a line that starts with ``python -m sb3_uduc`` is a command.
  Commands with ``--help``/``-h`` or ``--list`` are run by the fast tests, commands with ``--quick`` by the slow
  test; all others (training runs, sweeps) are not run. ``python`` is this interpreter; each command runs in a
  temporary working directory and must exit with 0.
"""

from __future__ import annotations

import ast
import importlib.util
import json
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parent.parent
#: The pages whose code is run and whose links are checked.
PAGES: tuple[Path, ...] = (REPO / "README.md", *sorted((REPO / "docs").glob("*.md")))
#: Pages whose links are checked as well (the pages above link into them).
LINKED_PAGES: tuple[Path, ...] = (REPO / "RESULTS.md", REPO / "BENCHMARKS.md")
#: Time limit of one runnable Python block, in seconds: a guard against a hang, not a speed check (blocks take
#: a few seconds idle, the Quick start at ``learn(10)`` ~30 s; a machine busy with two training runs makes that
#: 2-3x slower, and 60 s failed there).
BLOCK_LIMIT_S = 120
#: Time limit of one block marked ``<!-- slow: ... -->`` or of one ``--quick`` command, in seconds.
SLOW_LIMIT_S = 900
#: Time limit of one ``--help`` / ``--list`` command, in seconds (its imports take seconds on a loaded machine).
COMMAND_LIMIT_S = 120
#: Flags of the commands the fast tests run, and of those the slow test runs.
FAST_FLAGS = frozenset({"--help", "-h", "--list"})
SLOW_FLAGS = frozenset({"--quick"})

_FENCE = re.compile(r"^\s*(`{3,}|~{3,})\s*([\w+-]*)")
_MARKER = re.compile(r"^\s*<!--\s*(skip|slow)\b[^>]*-->\s*$")
_LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_INLINE_CODE = re.compile(r"(`+).+?\1")
_HEADING = re.compile(r"^\s{0,3}#{1,6}\s+(.*?)\s*#*\s*$")


@dataclass(frozen=True)
class Block:
    """A fenced code block of a page.

    :param page: the Markdown file
    :param line: 1-based line of the opening fence
    :param lang: the fence's info string in lower case (``python``, ``bash``, ...)
    :param code: the block's text
    :param marker: ``"skip"``, ``"slow"`` or ``""`` (the HTML comment on the line before the fence); ``"imports"``
        for the import statements of a block (:func:`imports_of`)
    """

    page: Path
    line: int
    lang: str
    code: str
    marker: str

    @property
    def where(self) -> str:
        """``page:line``, the page relative to the repository (``page:line imports`` for :func:`imports_of`)."""
        suffix = " imports" if self.marker == "imports" else ""
        return f"{self.page.relative_to(REPO)}:{self.line}{suffix}"


def parse_blocks(page: Path) -> list[Block]:
    """The fenced code blocks of a Markdown page.

    :param page: the Markdown file
    :return: its blocks in order
    """
    lines = page.read_text(encoding="utf-8").splitlines()
    blocks: list[Block] = []
    i = 0
    while i < len(lines):
        match = _FENCE.match(lines[i])
        if not match:
            i += 1
            continue
        fence, lang = match.group(1), match.group(2).lower()
        prev = next((lines[j] for j in range(i - 1, -1, -1) if lines[j].strip()), "")
        marker = _MARKER.match(prev)
        end = i + 1
        while end < len(lines) and not lines[end].strip().startswith(fence):
            end += 1
        code = "\n".join(lines[i + 1 : end]) + "\n"
        blocks.append(Block(page, i + 1, lang, code, marker.group(1) if marker else ""))
        i = end + 1
    return blocks


def text_lines(page: Path) -> list[str]:
    """A page's lines with the fenced code blocks blanked out (line numbers kept).

    :param page: the Markdown file
    :return: the lines links and headings are read from
    """
    lines = page.read_text(encoding="utf-8").splitlines()
    for block in parse_blocks(page):  # the opening fence, the code and the closing fence
        for i in range(block.line - 1, min(block.line + block.code.count("\n") + 1, len(lines))):
            lines[i] = ""
    return lines


def github_anchors(page: Path) -> set[str]:
    """The anchors GitHub gives the headings of a page: lower case, punctuation dropped, spaces as hyphens.

    :param page: the Markdown file
    :return: every heading's slug, repeated headings numbered ``-1``, ``-2``, ... as GitHub does
    """
    seen: dict[str, int] = {}
    anchors: set[str] = set()
    for line in text_lines(page):
        match = _HEADING.match(line)
        if not match:
            continue
        text = re.sub(r"<[^>]+>", "", match.group(1)).strip().lower()
        slug = re.sub(r"[^\w\- ]", "", text).replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        anchors.add(slug if n == 0 else f"{slug}-{n}")
    return anchors


def relative_links(page: Path) -> list[tuple[int, str]]:
    """The relative link targets of a page, outside code (no ``http(s):`` or other scheme links).

    :param page: the Markdown file
    :return: ``(line, target)`` pairs
    """
    links: list[tuple[int, str]] = []
    for number, line in enumerate(text_lines(page), start=1):
        for match in _LINK.finditer(_INLINE_CODE.sub("", line)):
            target = match.group(1)
            if not re.match(r"^[a-z][a-z0-9+.-]*:", target, re.IGNORECASE):
                links.append((number, target))
    return links


def python_blocks(marker: str) -> list[Block]:
    """The Python blocks of :data:`PAGES` with the given marker.

    :param marker: ``""`` (run by the fast test), ``"slow"`` or ``"skip"``
    :return: the blocks
    """
    blocks = (b for page in PAGES for b in parse_blocks(page))
    return [b for b in blocks if b.lang in ("python", "py") and b.marker == marker]


def command_kind(argv: list[str]) -> str | None:
    """Whether a shell line is a command the tests run.

    :param argv: the line, split like a shell does
    :return: ``"fast"``, ``"slow"`` or ``None`` (not run)
    """
    if len(argv) < 3 or argv[:2] != ["python", "-m"] or argv[2].split(".")[0] != "sb3_uduc":
        return None
    if FAST_FLAGS & set(argv):
        return "fast"
    return "slow" if SLOW_FLAGS & set(argv) else None


def shell_lines() -> list[tuple[str, list[str]]]:
    """Every command line of the bash blocks of :data:`PAGES`.

    :return: ``(page:line, argv)`` pairs, ``argv`` split as a shell does (comments dropped)
    """
    out: list[tuple[str, list[str]]] = []
    for page in PAGES:
        for block in parse_blocks(page):
            if block.lang not in ("bash", "sh", "shell"):
                continue
            for offset, line in enumerate(block.code.replace("\\\n", " ").splitlines(), start=1):
                argv = shlex.split(line, comments=True)
                if argv:
                    out.append((f"{page.relative_to(REPO)}:{block.line + offset}", argv))
    return out


def shell_commands(kind: str) -> list[tuple[str, list[str]]]:
    """The ``python -m sb3_uduc ...`` commands of a kind shown in the bash blocks of :data:`PAGES`, once each.

    :param kind: ``"fast"`` or ``"slow"`` (see :func:`command_kind`)
    :return: ``(page:line, argv)`` pairs, ``argv`` without the leading ``python``
    """
    out: dict[tuple[str, ...], str] = {}
    for where, argv in shell_lines():
        if command_kind(argv) == kind:
            out.setdefault(tuple(argv[1:]), where)
    return [(where, list(argv)) for argv, where in out.items()]


def imports_of(block: Block) -> Block:
    """A block made of the module-level import statements of ``block`` (to check a skipped block's imports).

    :param block: a Python block
    :return: the same page and line, only its imports, marked ``"imports"``
    """
    tree = ast.parse(block.code)
    lines = [ast.unparse(node) for node in tree.body if isinstance(node, (ast.Import, ast.ImportFrom))]
    return Block(block.page, block.line, block.lang, "\n".join(lines) + "\n", "imports")


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    env.setdefault("OMP_NUM_THREADS", "1")
    env.setdefault("MUJOCO_GL", "egl")
    return env


#: Runs the blocks listed in the JSON file argv[1]; after each block it rewrites argv[2] with the results so far.
_RUNNER = r"""
import contextlib, io, json, os, signal, sys, tempfile, time, traceback

class BlockTimeout(Exception):
    pass

def on_alarm(signum, frame):
    raise BlockTimeout("the block ran past its time limit")

signal.signal(signal.SIGALRM, on_alarm)
results = []
for block in json.load(open(sys.argv[1])):
    out, ok, error, start = io.StringIO(), True, "", time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        os.chdir(tmp)
        signal.alarm(block["limit"])
        try:
            with contextlib.redirect_stdout(out):
                exec(compile(block["code"], block["where"], "exec"), {"__name__": "__main__"})
        except BaseException:
            ok, error = False, traceback.format_exc()
        finally:
            signal.alarm(0)
            os.chdir(os.path.dirname(sys.argv[2]))
    results.append({"ok": ok, "error": error, "stdout": out.getvalue()[-3000:], "s": time.perf_counter() - start})
    with open(sys.argv[2], "w") as f:
        json.dump(results, f)
"""


def run_blocks(blocks: list[Block], limit_s: int, tmp: Path) -> dict[str, dict[str, Any]]:
    """Run Python blocks in one subprocess, each in a fresh namespace and a fresh working directory.

    :param blocks: the blocks
    :param limit_s: time limit per block, in seconds
    :param tmp: a folder for the runner's files
    :return: ``page:line`` -> ``{"ok", "error", "stdout", "s"}``
    """
    spec, result = tmp / "blocks.json", tmp / "results.json"
    spec.write_text(json.dumps([{"where": b.where, "code": b.code, "limit": limit_s} for b in blocks]))
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _RUNNER, str(spec), str(result)],
            cwd=tmp,
            env=_env(),
            capture_output=True,
            text=True,
            timeout=limit_s * len(blocks) + 120,
            check=False,
        )
        ended = f"the runner exited with {proc.returncode}:\n{proc.stderr[-3000:]}"
    except subprocess.TimeoutExpired:
        ended = "the runner was stopped at its time limit"
    rows = json.loads(result.read_text()) if result.exists() else []
    out = {b.where: row for b, row in zip(blocks, rows, strict=False)}
    for b in blocks[len(rows) :]:
        out[b.where] = {"ok": False, "error": f"not reached: {ended}", "stdout": ""}
    return out


def _assert_ran(results: dict[str, dict[str, Any]], block: Block) -> None:
    row = results[block.where]
    assert row["ok"], f"{block.where} failed:\n{block.code}\n{row['error']}\nits stdout:\n{row['stdout']}"


def _assert_exits_0(argv: list[str], where: str, tmp: Path, limit_s: int) -> None:
    proc = subprocess.run(
        [sys.executable, *argv],
        cwd=tmp,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=limit_s,
        check=False,
    )
    command = f"python {shlex.join(argv)}"
    assert proc.returncode == 0, f"{where}: `{command}` exited with {proc.returncode}:\n{proc.stderr[-3000:]}"


# ------------------------------------------------------------------------------------------------ links


@pytest.mark.parametrize("page", [*PAGES, *LINKED_PAGES], ids=lambda p: str(p.relative_to(REPO)))
def test_relative_links_resolve(page: Path) -> None:
    broken = []
    for line, target in relative_links(page):
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            broken.append(f"line {line}: {target} (no such file)")
        elif anchor and dest.suffix == ".md" and anchor.lower() not in github_anchors(dest):
            broken.append(f"line {line}: {target} (no heading with the anchor #{anchor} in {dest.name})")
    assert not broken, f"{page.relative_to(REPO)}: broken links:\n" + "\n".join(broken)


def test_the_checker_finds_links_anchors_and_blocks(tmp_path: Path) -> None:
    page = tmp_path / "page.md"
    page.write_text(
        "# Top `code` (x)\n\nSee [a](other.md#top-code-x), `[not](a-link.md)`, ![img](pic.png),\n"
        "[web](https://example.org).\n\n## Top `code` (x)\n\n<!-- skip: slow -->\n```python\n# [b](c.md)\nx = 1\n```\n"
    )
    assert relative_links(page) == [(3, "other.md#top-code-x"), (3, "pic.png")]
    assert github_anchors(page) == {"top-code-x", "top-code-x-1"}
    (block,) = parse_blocks(page)
    assert (block.line, block.lang, block.code, block.marker) == (9, "python", "# [b](c.md)\nx = 1\n", "skip")
    assert command_kind(shlex.split("python -m sb3_uduc eval --list  # all", comments=True)) == "fast"
    assert command_kind(["python", "-m", "sb3_uduc", "eval", "--quick"]) == "slow"
    assert command_kind(["python", "-m", "sb3_uduc", "train", "--env", "x"]) is None
    assert command_kind(["python", "benchmarks/x.py", "--help"]) is None


# ---------------------------------------------------------------------------------------- python blocks

FAST_BLOCKS = python_blocks("")
SLOW_BLOCKS = python_blocks("slow")
#: The imports of the blocks that are not run fast (a moved module shows up without running them).
IMPORT_BLOCKS = [imports_of(b) for b in [*SLOW_BLOCKS, *python_blocks("skip")]]


def test_the_runner_reports_failures_and_time_limits(tmp_path: Path) -> None:
    page = REPO / "README.md"
    blocks = [
        Block(page, 1, "python", "print('hi')\n", ""),
        Block(page, 2, "python", "1 / 0\n", ""),
        Block(page, 3, "python", "while True:\n    pass\n", ""),
        Block(page, 4, "python", "import os; print(os.listdir('.'))\n", ""),
    ]
    results = run_blocks(blocks, 1, tmp_path)
    assert [results[b.where]["ok"] for b in blocks] == [True, False, False, True]
    assert results["README.md:1"]["stdout"] == "hi\n"
    assert "ZeroDivisionError" in results["README.md:2"]["error"]
    assert "time limit" in results["README.md:3"]["error"]
    assert results["README.md:4"]["stdout"] == "[]\n"  # a fresh, empty working directory


def test_every_python_block_compiles() -> None:
    for block in [*FAST_BLOCKS, *SLOW_BLOCKS, *python_blocks("skip")]:
        compile(block.code, block.where, "exec")


def test_the_readme_keeps_its_setup_commands_and_runnable_examples() -> None:
    setup = "\n".join(b.code for b in parse_blocks(REPO / "README.md") if b.lang == "bash")
    assert "make install   # creates .venv" in setup and "make test      # the fast test suite" in setup
    makefile = (REPO / "Makefile").read_text()
    assert "\ninstall:" in makefile and "\ntest:" in makefile
    assert len(FAST_BLOCKS) >= 5 and SLOW_BLOCKS and shell_commands("fast"), "the docs lost their examples"


@pytest.fixture(scope="module")
def fast_results(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    """The results of every fast Python block, from one subprocess."""
    return run_blocks([*IMPORT_BLOCKS, *FAST_BLOCKS], BLOCK_LIMIT_S, tmp_path_factory.mktemp("docs_blocks"))


@pytest.mark.parametrize("block", FAST_BLOCKS, ids=[b.where for b in FAST_BLOCKS])
def test_python_block_runs(block: Block, fast_results: dict[str, dict[str, Any]]) -> None:
    _assert_ran(fast_results, block)


@pytest.mark.parametrize("block", IMPORT_BLOCKS, ids=[b.where for b in IMPORT_BLOCKS])
def test_imports_of_skipped_and_slow_blocks_resolve(
    block: Block, fast_results: dict[str, dict[str, Any]]
) -> None:
    _assert_ran(fast_results, block)


def quick_start() -> tuple[Block, list[str]]:
    """The README's Quick start block and the lines the README says it printed.

    :return: the block (marked slow) and the ``text`` block after it, one printed line each
    """
    blocks = parse_blocks(REPO / "README.md")
    i = next(i for i, b in enumerate(blocks) if b.lang == "python" and "model.learn(2_000)" in b.code)
    printed = next(b for b in blocks[i + 1 :] if b.lang == "text")
    return blocks[i], printed.code.splitlines()


_QUICK_START, _QUICK_START_PRINTED = quick_start()
_RESULT_LINE = re.compile(r"^(UDUC/\S+): (\d+) \+- (\d+)$")


def _results(lines: list[str]) -> dict[str, tuple[int, int]]:
    return {m[1]: (int(m[2]), int(m[3])) for m in map(_RESULT_LINE.match, lines) if m}


def test_the_quick_start_evaluation_is_seeded(tmp_path: Path) -> None:
    """The Quick start without its training: two runs print the same numbers (its evaluation envs are seeded)."""
    short = _QUICK_START.code.replace("model.learn(2_000)", "model.learn(10)")
    assert short != _QUICK_START.code and "env.reset(seed=" in short
    page = REPO / "README.md"
    blocks = [Block(page, -1, "python", short, ""), Block(page, -2, "python", short, "")]
    results = run_blocks(blocks, BLOCK_LIMIT_S, tmp_path)
    first, second = (results[b.where] for b in blocks)
    assert first["ok"] and second["ok"], first["error"] + second["error"]
    printed = _results(first["stdout"].splitlines())
    assert len(printed) == 3 and printed == _results(second["stdout"].splitlines())
    assert set(printed) == set(_results(_QUICK_START_PRINTED))  # the same three tasks as the README shows


@pytest.mark.slow
def test_the_quick_start_prints_what_the_readme_says(tmp_path: Path) -> None:
    """The README's Quick start, run: its mean returns are those the README shows (within 5 of 100, for
    floating-point differences between CPUs; on the machine that wrote the README they are equal)."""
    row = run_blocks([_QUICK_START], SLOW_LIMIT_S, tmp_path)[_QUICK_START.where]
    assert row["ok"], row["error"]
    got, expected = _results(row["stdout"].splitlines()), _results(_QUICK_START_PRINTED)
    assert len(expected) == 3 and set(got) == set(expected), (got, expected)
    for env_id, (mean, _) in expected.items():
        assert abs(got[env_id][0] - mean) <= 5, (
            f"{env_id}: printed {got[env_id]}, the README says {expected[env_id]}"
        )


#: The slow blocks run by :func:`test_slow_python_block_runs` (the Quick start has its own test, above).
OTHER_SLOW_BLOCKS = [b for b in SLOW_BLOCKS if b.where != _QUICK_START.where]


@pytest.mark.slow
@pytest.mark.parametrize("block", OTHER_SLOW_BLOCKS, ids=[b.where for b in OTHER_SLOW_BLOCKS])
def test_slow_python_block_runs(block: Block, tmp_path: Path) -> None:
    _assert_ran(run_blocks([block], SLOW_LIMIT_S, tmp_path), block)


# ------------------------------------------------------------------------------------------- commands

FAST_COMMANDS = shell_commands("fast")
SLOW_COMMANDS = shell_commands("slow")


def test_the_modules_and_scripts_of_the_commands_exist() -> None:
    missing = []
    for where, argv in shell_lines():
        if argv[:2] == ["python", "-m"] and argv[2].split(".")[0] == "sb3_uduc":
            if importlib.util.find_spec(argv[2]) is None:
                missing.append(f"{where}: no module {argv[2]}")
        elif (
            argv[0] == "python"
            and len(argv) > 1
            and argv[1].endswith(".py")
            and not (REPO / argv[1]).exists()
        ):
            missing.append(f"{where}: no script {argv[1]}")
    assert not missing, "\n".join(missing)


@pytest.mark.parametrize(("where", "argv"), FAST_COMMANDS, ids=[shlex.join(a) for _, a in FAST_COMMANDS])
def test_help_and_list_commands_exit_0(where: str, argv: list[str], tmp_path: Path) -> None:
    _assert_exits_0(argv, where, tmp_path, COMMAND_LIMIT_S)


@pytest.mark.slow
@pytest.mark.parametrize(("where", "argv"), SLOW_COMMANDS, ids=[shlex.join(a) for _, a in SLOW_COMMANDS])
def test_quick_commands_exit_0(where: str, argv: list[str], tmp_path: Path) -> None:
    _assert_exits_0(argv, where, tmp_path, SLOW_LIMIT_S)

"""Every snippet of the README and of docs/ runs, so none can break again.

Each fenced block is one test, run in a folder shared by the blocks of its file (in order):

- ``python``: run as a script (a fresh interpreter);
- ``sh``: each line a command. ``rodfmu ...`` runs as written; a script
  (``python examples/x.py --opt``, ``benchmarks/...``) runs with ``--help`` and every option
  the line uses must be in that help (the scripts' real runs take minutes); ``make T``: T is a
  target of the Makefile; ``pip install 'rodfmu[x]'``: x is an extra of pyproject.toml;
  ``python -m pytest F``: F exists;
- ``toml``: a valid scene (or part of one);
- a block without a language is text (a file layout, a transcript) and is not run.

A comment ``<!-- snippet: ... -->`` on the line before a block changes how it runs:
``skip REASON`` (not runnable here: say why), ``cheap "OLD" "NEW" ...`` (a shorter form:
each OLD must occur in the block), ``fmu`` (needs the FMU: build/RodFMU.fmu is replaced by
one built for the session), ``after`` (runs after the block before it in the same file).
docs/api.md is generated (signatures, not snippets) and not run.
"""
from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FILES = [ROOT / "README.md"] + sorted(p for p in (ROOT / "docs").glob("*.md")
                                      if p.name != "api.md")
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)
MARKER = re.compile(r"<!--\s*snippet:\s*(.*?)\s*-->\s*$")
FMU_IN_DOCS = "build/RodFMU.fmu"
TIMEOUT = 900                     # [s] one block, on a loaded 2-core machine


@dataclass
class Block:
    file: Path
    line: int
    lang: str
    code: str
    marker: list

    @property
    def id(self) -> str:
        return f"{self.file.relative_to(ROOT)}:{self.line}"

    def option(self, word: str) -> list | None:
        """The marker's arguments after ``word`` (up to the next keyword), or None."""
        if word not in self.marker:
            return None
        args = []
        for token in self.marker[self.marker.index(word) + 1:]:
            if token in ("skip", "cheap", "fmu", "after"):
                break
            args.append(token)
        return args


def _blocks(path: Path) -> list[Block]:
    text = path.read_text(encoding="utf-8")
    out = []
    for m in FENCE.finditer(text):
        before = text[:m.start()].rstrip("\n").splitlines()
        marker = MARKER.search(before[-1]) if before else None
        out.append(Block(path, text[:m.start()].count("\n") + 1, m.group(1), m.group(2),
                         shlex.split(marker.group(1)) if marker else []))
    return out


BLOCKS = [b for path in FILES for b in _blocks(path)]
DONE: dict = {}


def _cheap(block: Block) -> str:
    code = block.code
    pairs = block.option("cheap") or []
    assert len(pairs) % 2 == 0, f"{block.id}: cheap takes OLD NEW pairs"
    for old, new in zip(pairs[::2], pairs[1::2]):
        assert old in code, f"{block.id}: the cheap form's {old!r} is not in the block"
        code = code.replace(old, new)
    return code


def _run(argv, cwd, env=None) -> subprocess.CompletedProcess:
    proc = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=TIMEOUT,
                          env=env)
    assert proc.returncode == 0, (f"{' '.join(map(str, argv))} exited {proc.returncode}\n"
                                  f"{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}")
    return proc


def _run_python(code: str, cwd: Path, env) -> None:
    script = cwd / ".snippet.py"
    script.write_text(code, encoding="utf-8")
    _run([sys.executable, str(script)], cwd, env)


def _from_root(arg: str) -> str:
    """The docs run from the repository root: a path that exists there stands for that file."""
    return str(ROOT / arg) if "/" in arg and (ROOT / arg).exists() else arg


SCRIPT = re.compile(r"^(?:\.venv/bin/)?python3?$")


def _run_command(line: str, cwd: Path, env, block: Block) -> None:
    argv = shlex.split(line, comments=True)
    if not argv:
        return
    while argv and (argv[0] == "nice" or re.fullmatch(r"\w+=.*", argv[0])):
        argv = argv[1:]
    head, args = argv[0], argv[1:]
    if head == "rodfmu":
        _run([sys.executable, "-m", "rodfmu", *map(_from_root, args)], cwd, env)
    elif SCRIPT.match(head) and args[:2] == ["-m", "pytest"]:
        for name in args[2:]:
            if not name.startswith("-"):
                assert (ROOT / name).exists(), f"{block.id}: no test file {name}"
    elif SCRIPT.match(head) and args[:1] == ["-m"]:
        _run([sys.executable, *args], cwd, env)
    elif SCRIPT.match(head) and args:
        script = ROOT / args[0]
        assert script.is_file(), f"{block.id}: no script {args[0]}"
        help_text = _run([sys.executable, str(script), "--help"], cwd, env).stdout
        for opt in args[1:]:
            flag = opt.split("=")[0]
            if flag.startswith("--"):
                assert flag in help_text, f"{block.id}: {args[0]} has no option {flag}"
    elif head == "make":
        makefile = (ROOT / "Makefile").read_text()
        for target in args:
            assert re.search(rf"^{re.escape(target)}:", makefile, re.M), \
                f"{block.id}: the Makefile has no target {target}"
    elif head == "pip" and args[:1] == ["install"]:
        extras = re.findall(r"^(\w+) = \[", (ROOT / "pyproject.toml").read_text(), re.M)
        for arg in args[1:]:
            for named in re.findall(r"\[([\w,]+)\]", arg):
                for extra in named.split(","):
                    assert extra in extras, f"{block.id}: pyproject.toml has no extra {extra}"
    else:
        pytest.fail(f"{block.id}: cannot run {head!r} in a test: give the block a "
                    "<!-- snippet: skip REASON --> or <!-- snippet: cheap ... --> marker")


def _run_toml(code: str) -> None:
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    from rodfmu import Scene
    data = tomllib.loads(code)
    data.pop("base_state", None)
    Scene.from_dict(data)


@pytest.fixture(scope="session")
def snippet_fmu(tmp_path_factory):
    """(FMU path, cache folder) for the blocks marked fmu: the session's FMU at the place and
    with the cache folder that tests/test_fmu.py uses, so that one build and one compilation
    of its kernels serve both."""
    base = tmp_path_factory.getbasetemp()
    cache = base / "tmp" / f"rodfmu-cache-{os.getuid()}"
    cache.mkdir(mode=0o700, parents=True, exist_ok=True)
    path = base / "fmu" / "RodFMU.fmu"
    if not path.exists():               # the same build as tests/test_fmu.py's fixture
        from test_fmu import BUILD_CACHE
        from rodfmu.fmu.build import build_fmu
        build_fmu(path, cache_dir=BUILD_CACHE)
    return path, cache


def _execute(block: Block, workdirs, request) -> None:
    if block.id in DONE:
        return
    if block.option("after") is not None:
        earlier = [b for b in BLOCKS if b.file == block.file and b.line < block.line]
        if earlier:
            _execute(earlier[-1], workdirs, request)
    cwd = workdirs(block.file)
    env = {**os.environ, "MPLBACKEND": "Agg"}
    code = _cheap(block)
    if block.option("fmu") is not None:
        fmu, cache = request.getfixturevalue("snippet_fmu")
        assert FMU_IN_DOCS in code, f"{block.id}: an fmu block names {FMU_IN_DOCS}"
        code = code.replace(FMU_IN_DOCS, str(fmu))
        env["RODFMU_CACHE_DIR"] = str(cache)
    if block.lang == "python":
        _run_python(code, cwd, env)
    elif block.lang in ("sh", "bash"):
        for line in code.splitlines():
            _run_command(line, cwd, env, block)
    elif block.lang == "toml":
        _run_toml(code)
    DONE[block.id] = True


@pytest.fixture(scope="session")
def workdirs(tmp_path_factory):
    folders = {}

    def folder(path: Path) -> Path:
        if path not in folders:
            folders[path] = tmp_path_factory.mktemp(path.stem)
        return folders[path]
    return folder


# files whose blocks wait for markers, and why (the lead's FMU rewrite owns docs/fmu.md)
PENDING: dict = {}          # file -> why its blocks cannot run yet


@pytest.mark.parametrize("block", BLOCKS, ids=[b.id for b in BLOCKS])
def test_snippet_runs(block, workdirs, request):
    pending = PENDING.get(str(block.file.relative_to(ROOT)))
    if pending:
        pytest.skip(pending)
    reason = block.option("skip")
    if reason is not None:
        assert reason, f"{block.id}: a skipped block says why"
        pytest.skip(" ".join(reason))
    if block.lang in ("", "text", "console"):
        pytest.skip("text, not a command")
    assert block.lang in ("python", "sh", "bash", "toml"), \
        f"{block.id}: unknown block language {block.lang!r}"
    _execute(block, workdirs, request)


def test_every_runnable_block_is_found():
    """The README's own path is among the blocks: the Python example, then the commands."""
    readme = [b for b in BLOCKS if b.file.name == "README.md"]
    assert [b.lang for b in readme][:3] == ["sh", "sh", "python"]
    assert any("rodfmu animate run.h5" in b.code for b in readme)

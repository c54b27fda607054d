"""Every command of the README is a test, so an example can never rot.

The README's shell blocks (```` ```bash ````/```` ```sh ````/```` ```console ````) are split into
commands (backslash continuations joined, trailing ``# comments`` dropped) and run in README order
from one clean temporary folder, which holds links to the clone's tracked top-level entries
(``examples/``, ``app/``, ...) and nothing else, so outputs such as ``out/b1`` start absent:

* ``flutterlab ...``: run as written (the console script, else ``python -m flutterlab.cli``) and must
  exit with status 0 (an ``identify`` line run with a ``[test: ...]`` smoke budget may exit 3, "not
  converged", which must then be said);
* ``flutterlab serve ...`` and ``panel serve ...``: started on a free loopback port, every page they
  serve must answer HTTP 200 with a Bokeh document, then they are stopped;
* ``export NAME=...``: evaluated by ``bash`` as written; the variable is set for the commands after it;
* ``pip install ...`` and ``python -m pytest ...``: not run here (``.ci/run`` runs exactly those);
  ``python -m sphinx ...`` (the docs build) is run by ``tests/test_docs.py``.

Convention for long commands: a trailing comment may carry ``[test: ARGS]``; when run as a test the
command gets ``ARGS`` appended (e.g. a smaller identification budget).  Every other word of the
line is run as written.  Commands that take longer than a few seconds are marked ``slow``
(``SLOW`` below), so ``python -m pytest -m "not slow"`` stays fast.

A command that reads a shipped dataset (``--data bristol-cfg1``) needs :mod:`flutterlab.datasets`;
while that module does not exist the test is a strict xfail (it must fail, and turns into a normal
test, which must pass, once the module lands).

The README's ```` ```python ```` blocks run the same way, each in a fresh interpreter in the same
folder (a snippet importing :mod:`flutterlab.datasets` follows the same rule).
"""

from __future__ import annotations

import importlib.util
import os
import re
import shlex
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"

SHELL_LANGS = {"bash", "sh", "shell", "console"}
# subcommands whose README lines take more than a few seconds (identification, pseudo data, servers)
SLOW = {("flutterlab", "identify"), ("flutterlab", "select"), ("flutterlab", "pseudo"), ("flutterlab", "serve"),
        ("panel", "serve")}
TIMEOUT_S = 900
_HAS_DATASETS = importlib.util.find_spec("flutterlab.datasets") is not None


# ------------------------------------------------------------------ extraction
def fenced_blocks(text: str) -> list[tuple[str, str, int]]:
    """``[(language, body, line number of the opening fence), ...]`` of the fenced blocks of ``text``."""
    out, lang, body, start = [], None, [], 0
    for i, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if lang is None:
            if s.startswith("```"):
                lang, body, start = s[3:].strip().lower() or "text", [], i
        elif s.startswith("```"):
            out.append((lang, "\n".join(body), start))
            lang = None
        else:
            body.append(line)
    return out


def _strip_comment(line: str) -> tuple[str, str]:
    """``(command, comment)`` of one shell line: the first ``#`` outside quotes that starts a word."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i].rstrip(), line[i + 1:].strip()
    return line.rstrip(), ""


def shell_commands(body: str, first_line: int) -> list[dict]:
    """Commands of a shell block: ``{"argv", "extra", "comment", "line", "text"}`` each."""
    cmds, buf, comments, start = [], [], [], None
    for k, raw in enumerate(body.splitlines(), first_line + 1):
        line = raw.rstrip()
        if not line.strip() and not buf:
            continue
        if line.lstrip().startswith("$ "):
            line = line.lstrip()[2:]
        if start is None:
            start = k
        cont = line.endswith("\\")
        code, comment = _strip_comment(line[:-1] if cont else line)
        buf.append(code)
        if comment:
            comments.append(comment)
        if cont:
            continue
        text = " ".join(p.strip() for p in buf if p.strip())
        comment = " ".join(comments)
        buf, comments, line0, start = [], [], start, None
        if not text:
            continue
        extra = []
        for m in re.finditer(r"\[test:\s*([^\]]*)\]", comment):
            extra += shlex.split(m.group(1))
        argv, part = shlex.split(text), []
        for tok in argv + ["&&"]:  # `a && b` is two commands
            if tok == "&&":
                if part:
                    cmds.append({"argv": part, "extra": [], "comment": comment, "line": line0, "text": shlex.join(part),
                                 "raw": text})
                part = []
            else:
                part.append(tok)
        cmds[-1]["extra"] = extra  # a [test: ...] tag belongs to the last command of the line
    if buf:
        raise ValueError(f"README line {start}: a command ends with a backslash continuation")
    return cmds


def readme_commands() -> list[dict]:
    cmds = []
    for lang, body, start in fenced_blocks(README.read_text(encoding="utf-8")):
        if lang in SHELL_LANGS:
            for c in shell_commands(body, start):
                c["kind"] = "shell"
                cmds.append(c)
        elif lang in ("python", "py"):
            cmds.append({"kind": "python", "text": body, "line": start, "argv": [], "extra": [], "comment": ""})
    return cmds


def classify(cmd: dict) -> str:
    """``run``, ``serve``, ``python`` or ``skip`` (installs and the test command itself)."""
    if cmd["kind"] == "python":
        return "python"
    argv = cmd["argv"]
    if argv[:2] in (["flutterlab", "serve"], ["panel", "serve"]):
        return "serve"
    if argv[:1] == ["export"] and len(argv) >= 2 and "=" in argv[1]:
        return "export"
    if argv[:1] == ["flutterlab"]:
        return "run"
    if argv[:1] in (["pip"], ["pip3"]) or argv[1:3] == ["-m", "pip"] or argv[1:3] == ["-m", "pytest"]:
        return "skip"
    if argv[1:3] == ["-m", "sphinx"]:  # the docs build: tests/test_docs.py runs this very line
        return "skip"
    raise AssertionError(f"README line {cmd['line']}: no rule to test {cmd['text']!r}; add one to tests/test_readme.py")


def needs_dataset(cmd: dict) -> bool:
    if cmd["kind"] == "python":
        return "flutterlab.datasets" in cmd["text"]
    argv = cmd["argv"]
    for flag, val in zip(argv, argv[1:]):
        if flag == "--data" and not re.search(r"[/\\.]", val):  # a name, not a file
            return True
    return False


COMMANDS = readme_commands()


def _id(cmd):
    head = cmd["text"].splitlines()[0] if cmd["kind"] == "python" else " ".join(cmd["argv"][:3])
    return f"L{cmd['line']}:{head[:40]}"


def _outputs(cmd) -> list[str]:
    argv = cmd["argv"]
    return [v for flag, v in zip(argv, argv[1:]) if flag == "--out"]


def _params():
    """One param per command; a command that reads what a slow (or expected-to-fail) line wrote
    (``--out out/id1`` ... ``flutterlab onset out/id1``) inherits that line's marks."""
    out, slow_outputs, xfail_outputs = [], set(), set()
    for c in COMMANDS:
        kind = classify(c)
        if kind == "skip":
            continue
        reads = lambda paths: any(a == p or a.startswith(p.rstrip("/") + "/") for a in c["argv"][1:] for p in paths)  # noqa: E731
        slow = tuple(c["argv"][:2]) in SLOW or reads(slow_outputs)
        xfail = (needs_dataset(c) and not _HAS_DATASETS) or reads(xfail_outputs)
        marks = []
        if slow:
            marks.append(pytest.mark.slow)
            slow_outputs.update(_outputs(c))
        if xfail:
            marks.append(pytest.mark.xfail(strict=True, reason="needs the shipped datasets (flutterlab.datasets, #10 item 1)"))
            xfail_outputs.update(_outputs(c))
        out.append(pytest.param(c, marks=marks, id=_id(c)))
    return out


# ---------------------------------------------------------------- the folder
@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    """A clean folder that looks like the clone's root: links to its tracked top-level entries."""
    d = tmp_path_factory.mktemp("readme")
    try:
        tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
        tops = sorted({t.split("/")[0] for t in tracked})
    except (OSError, subprocess.CalledProcessError):
        tops = [p.name for p in ROOT.iterdir() if not p.name.startswith(".")]
    for name in tops:
        if (ROOT / name).exists() and name not in ("out",):
            (d / name).symlink_to(ROOT / name)
    return d


EXPORTED: dict[str, str] = {}  # variables the README's `export NAME=...` lines set, for the commands after them


def _env():
    src = str(ROOT / "src")
    return dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=src + os.pathsep + os.environ.get("PYTHONPATH", ""),
                **EXPORTED)


def _argv(cmd):
    argv = list(cmd["argv"]) + list(cmd["extra"])
    if argv[0] == "flutterlab":
        exe = shutil.which("flutterlab")
        # the console script of this checkout's package (PYTHONPATH puts this src first either way)
        return ([exe] if exe else [sys.executable, "-m", "flutterlab.cli"]) + argv[1:]
    if argv[0] == "panel":
        return [sys.executable, "-m", "panel"] + argv[1:]
    return argv


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ---------------------------------------------------------------- the tests
def test_readme_has_the_examples():
    kinds = [classify(c) for c in COMMANDS]
    assert kinds.count("run") >= 5 and "serve" in kinds and "python" in kinds
    assert any(c["argv"][:3] == ["python", "-m", "pytest"] for c in COMMANDS), "the test command"
    assert any(c["argv"][:3] == ["python", "-m", "pytest"] and "not slow" in c["text"] for c in COMMANDS), \
        "the fast subset command"
    assert any("pip install" in c["text"] and ".[test]" in c["text"] for c in COMMANDS), "the test install"


def test_extraction_joins_continuations_and_reads_budgets():
    body = ("flutterlab a --x 1 \\\n    --y 'a # b'   # note [test: --z 3]\n# only a comment\n\n"
            "pip install -e . && flutterlab b")
    cmds = shell_commands(body, 10)
    assert [c["argv"] for c in cmds] == [["flutterlab", "a", "--x", "1", "--y", "a # b"],
                                         ["pip", "install", "-e", "."], ["flutterlab", "b"]]
    assert cmds[0]["extra"] == ["--z", "3"] and cmds[0]["line"] == 11 and cmds[2]["line"] == 15
    with pytest.raises(ValueError):
        shell_commands("flutterlab a \\", 1)


def test_a_broken_command_fails(workdir):
    """The harness reports a failing command (it is not a test that cannot fail)."""
    cmd = shell_commands("flutterlab continue no-such-model -H 3 --out out/x", 1)[0]
    proc = subprocess.run(_argv(cmd), cwd=workdir, env=_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0 and "no-such-model" in (proc.stderr + proc.stdout)


@pytest.mark.parametrize("cmd", _params())
def test_readme_command(cmd, workdir):
    kind = classify(cmd)
    if kind == "python":
        proc = subprocess.run([sys.executable, "-c", cmd["text"]], cwd=workdir, env=_env(), capture_output=True,
                              text=True, timeout=TIMEOUT_S)
        assert proc.returncode == 0, f"README line {cmd['line']} (python):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
        return
    if kind == "export":  # evaluated by bash as written (command substitution included); kept for later lines
        name = cmd["raw"].split(None, 1)[1].split("=", 1)[0]
        proc = subprocess.run(["bash", "-c", f'{cmd["raw"]}\nprintf %s "${{{name}}}"'], cwd=workdir, env=_env(),
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0 and proc.stdout, f"README line {cmd['line']}: {cmd['raw']}\n{proc.stderr[-2000:]}"
        EXPORTED[name] = proc.stdout
        return
    if kind == "run":
        proc = subprocess.run(_argv(cmd), cwd=workdir, env=_env(), capture_output=True, text=True, timeout=TIMEOUT_S)
        # a [test: ...] budget is a smoke budget: an identification may then end "not converged" (exit 3, results
        # written and flagged), which is the honest outcome of that budget; anything else must exit 0
        ok = (0, 3) if cmd.get("extra") and cmd["argv"][1:2] == ["identify"] else (0,)
        if 3 in ok and proc.returncode == 3:
            assert "not converged" in proc.stdout + proc.stderr, proc.stderr[-2000:]
        assert proc.returncode in ok, (f"README line {cmd['line']}: {cmd['text']}\nexit {proc.returncode}\n"
                                      f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
        return
    _check_serve(cmd, workdir)


def _check_serve(cmd, workdir):
    """Start the server on a free loopback port, GET every page it serves (HTTP 200, a Bokeh page), stop it."""
    argv = _argv(cmd)
    port = _free_port()
    # the README's own --port/--address stay in argv; ours come last and win (argparse, bokeh both take the last)
    if cmd["argv"][0] == "panel":
        files = [a for a in cmd["argv"][2:] if not a.startswith("-")]
        expanded = []
        for pattern in files:
            hits = sorted(str(p.relative_to(workdir)) for p in workdir.glob(pattern))
            assert hits, f"README line {cmd['line']}: {pattern!r} matches nothing"
            expanded += hits
        argv = [sys.executable, "-m", "panel", "serve", *expanded,
                *[a for a in cmd["argv"][2:] + cmd["extra"] if a not in files]]
        argv += ["--port", str(port), "--address", "127.0.0.1", "--allow-websocket-origin", f"127.0.0.1:{port}"]
        pages = [Path(p).stem for p in expanded]
    else:
        argv += ["--port", str(port), "--address", "127.0.0.1"]
        if "--allow-websocket-origin" in cmd["argv"]:  # the line names other hosts: add the loopback one
            argv += ["--allow-websocket-origin", f"127.0.0.1:{port}"]
        pages = ["app"]
    log_path = workdir / f"serve-{cmd['line']}.log"
    with log_path.open("w") as log:
        proc = subprocess.Popen(argv, cwd=workdir, env=_env(), stdout=log, stderr=subprocess.STDOUT)
        try:
            t_end = time.time() + 300
            for page in pages:
                while True:
                    assert proc.poll() is None, f"README line {cmd['line']}: server exited\n{log_path.read_text()[-3000:]}"
                    try:
                        with urllib.request.urlopen(f"http://127.0.0.1:{port}/{page}", timeout=240) as r:
                            status, body = r.status, r.read().decode("utf-8", "replace")
                        break
                    except urllib.error.HTTPError as exc:  # a page that fails answers 500: that is the failure
                        raise AssertionError(f"README line {cmd['line']}: /{page} answered {exc.code}\n"
                                             f"{log_path.read_text()[-3000:]}") from exc
                    except OSError:
                        assert time.time() < t_end, f"README line {cmd['line']}: no answer from /{page}"
                        time.sleep(0.5)
                assert status == 200 and "bokeh" in body.lower(), (cmd["line"], page, status)
        finally:
            proc.terminate()
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(10)

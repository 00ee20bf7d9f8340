"""Parent side of the host-safety suite: run one case in a child process and judge it.

A case is a short script that drives one FMU the way an outside host does (plain fmpy or
libcosimpy, through :mod:`tests.host_safety.host`). :func:`run_case` runs it with a
timeout in a fresh interpreter, either the test's own environment or an *isolated view*:
``python -I -S`` with ``sys.path`` = the standard library plus a folder of links to
chosen installed packages (:func:`make_view`), which is what a host with only those
packages installed sees. Nothing is installed or downloaded.

:func:`survived` is the suite's verdict: the child was not killed by a signal (SIGSEGV,
SIGABRT, ...) and printed no "Fatal Python error" / "Segmentation fault"; a case that
steps may also check that no output went NaN or infinite (:func:`assert_clean`).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

HERE = Path(__file__).resolve().parent
SITE_PACKAGES = next(Path(p) for p in sys.path if p.endswith("site-packages") and Path(p, "fmpy").is_dir())

#: Installed packages (top-level names) of each isolated view.
FMPY = ("fmpy", "attr", "attrs", "jinja2", "markupsafe", "lark", "lxml", "msgpack", "numpy", "numpy.libs")
NUMERIC = ("scipy", "scipy.libs", "osqp", "joblib", "jinja2", "markupsafe")  # with osqp's own requirements
LIBCOSIM = ("libcosimpy",)
VIEWS = {
    "fmpy": FMPY,                                  # "a venv with only fmpy"
    "fmpy-numeric": FMPY + NUMERIC,                # fmpy, numpy, scipy, osqp: what the FMUs' pages ask for
    "libcosim": LIBCOSIM,                          # libcosimpy alone (no numpy)
    "libcosim-numeric": LIBCOSIM + ("numpy", "numpy.libs") + NUMERIC,
}

_CRASH_TEXT = ("Fatal Python error", "Segmentation fault", "corrupted double-linked list", "double free",
               "terminate called after throwing")


def make_view(folder: Path, packages: Sequence[str]) -> Path:
    """A folder of symbolic links to ``packages`` of this environment's site-packages."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for name in packages:
        target = SITE_PACKAGES / name
        if not target.exists():
            raise FileNotFoundError(f"view package: got {name!r}, expected it installed in {SITE_PACKAGES}")
        link = folder / name
        if not link.exists():
            link.symlink_to(target)
    return folder


@dataclass
class ChildResult:
    """What a child did: its return code (negative: killed by that signal) and its output."""

    returncode: int
    output: str
    seconds: float

    @property
    def signal(self) -> Optional[str]:
        if self.returncode < 0:
            try:
                return signal.Signals(-self.returncode).name
            except ValueError:
                return f"signal {-self.returncode}"
        return None

    def __str__(self) -> str:
        tail = "\n".join(self.output.splitlines()[-40:])
        return f"returncode {self.returncode} ({self.signal or 'no signal'}), {self.seconds:.1f} s; output:\n{tail}"


def preamble(view: Optional[Path]) -> str:
    # a host as a terminal starts it: Ctrl-C raises KeyboardInterrupt. A test run started in
    # the background (CI, `cmd &`) inherits SIGINT ignored, and then neither a SIGINT nor
    # _thread.interrupt_main() would reach the child at all
    lines = ["import sys", "import signal as _signal", "_signal.signal(_signal.SIGINT, _signal.default_int_handler)"]
    if view is not None:
        lines.append(f"sys.path.insert(0, {str(view)!r})")
    lines.append(f"sys.path.insert(0, {str(HERE)!r})")
    lines.append("from host import *  # noqa: F401,F403")
    return "\n".join(lines) + "\n"


def run_case(code: str, *args, view: Optional[Path] = None, env: Optional[dict] = None, timeout: float = 120.0,
             cwd: Optional[Path] = None, interrupt_after: Optional[float] = None) -> ChildResult:
    """Run ``code`` (dedented; the :mod:`host` helpers imported) in a child interpreter.

    Parameters
    ----------
    code : str
    *args
        ``sys.argv[1:]`` of the child.
    view : Path, optional
        An isolated view (:func:`make_view`): the child runs ``python -I -S`` with it.
    env : dict, optional
        Extra environment variables.
    interrupt_after : float, optional
        Send SIGINT (Ctrl-C) that many seconds after the child printed ``READY``.
    """
    script = preamble(view) + textwrap.dedent(code)
    command = [sys.executable] + (["-I", "-S"] if view is not None else []) + ["-c", script, *map(str, args)]
    full_env = dict(os.environ)
    full_env.pop("PYTHONFAULTHANDLER", None)
    full_env.update(env or {})
    start = time.monotonic()
    if interrupt_after is None:
        try:
            done = subprocess.run(command, capture_output=True, text=True, timeout=timeout, env=full_env, cwd=cwd)
        except subprocess.TimeoutExpired as err:
            out = (err.stdout or "") + (err.stderr or "") if isinstance(err.stdout, str) else ""
            return ChildResult(-signal.SIGKILL, out + f"\n(timed out after {timeout} s)", time.monotonic() - start)
        return ChildResult(done.returncode, done.stdout + done.stderr, time.monotonic() - start)
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=full_env,
                            cwd=cwd)
    lines = []
    deadline = start + timeout
    for line in proc.stdout:
        lines.append(line)
        if line.startswith("READY"):
            time.sleep(interrupt_after)
            proc.send_signal(signal.SIGINT)
            break
        if time.monotonic() > deadline:
            break
    try:
        rest, _ = proc.communicate(timeout=max(1.0, deadline - time.monotonic()))
    except subprocess.TimeoutExpired:
        proc.kill()
        rest, _ = proc.communicate()
    return ChildResult(proc.returncode, "".join(lines) + (rest or ""), time.monotonic() - start)


_ONCE: dict = {}


def run_case_once(code: str, *args, **options) -> ChildResult:
    """:func:`run_case`, run once per process for the same arguments: the parametrized
    tests that share one child (it checks every parameter and reports each, see
    :func:`section`) each read the same result. Under pytest-xdist a worker runs it at
    most once."""
    key = (code, tuple(map(str, args)), repr(sorted(options.items())))
    if key not in _ONCE:
        _ONCE[key] = run_case(code, *args, **options)
    return _ONCE[key]


def section(result: ChildResult, label: str) -> str:
    """The output of one part of a shared child: from its line ``== <label>`` to the next
    ``== `` line. Empty when the child never got there (it died on an earlier part: the
    test then fails with the whole :class:`ChildResult`)."""
    lines = result.output.splitlines()
    try:
        start = lines.index(f"== {label}")
    except ValueError:
        return ""
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("== ")), len(lines))
    return "\n".join(lines[start + 1:end])


def survived(result: ChildResult) -> bool:
    """No signal death, no crash report."""
    return result.returncode >= 0 and not any(text in result.output for text in _CRASH_TEXT)


def assert_survived(result: ChildResult, *expected: str) -> None:
    """The child survived and printed every ``expected`` text."""
    assert survived(result), f"the host died: {result}"
    missing = [text for text in expected if text not in result.output]
    assert not missing, f"expected {missing} in the output; {result}"


def assert_clean(result: ChildResult) -> None:
    """No ``check_finite`` of the child (:func:`host.check_finite`) saw a NaN or infinite output."""
    assert "NON-FINITE OUTPUTS" not in result.output, result


def tampered(kind, folder: Path) -> Path:
    """A copy of the kind's FMU in ``folder`` whose model description names another GUID
    (FMI 2) / instantiation token (FMI 3) than its code."""
    out = Path(folder) / kind.path.name
    with zipfile.ZipFile(kind.path) as src, zipfile.ZipFile(out, "w") as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                key = "guid" if kind.fmi == 2 else "instantiationToken"
                start = text.index(f'{key}="') + len(key) + 2
                text = text[:start] + "{00000000-0000-0000-0000-000000000000}" + text[text.index('"', start):]
                data = text.encode()
            dst.writestr(item, data)
    return out


def exit_with_instances_alive(fmu_spec: str, folder: Path, instances: int) -> None:
    """A child that instantiates, initializes and steps ``instances`` instances of the FMU
    (extracted under ``folder``), leaves them alive and exits normally; it must survive."""
    result = run_case(f'''
        import json
        k = json.loads(sys.argv[1])
        alive = []
        for n in range({int(instances)}):
            f = Fmpy(k["fmu"], unzipdir=extract_to(k["fmu"], sys.argv[2] + str(n)), name=f"i{{n}}")
            f.init()
            set_inputs(f, k)
            f.step(1e-3)
            alive.append(f)
        say("exiting with", len(alive), "instances")
    ''', fmu_spec, folder)
    assert_survived(result, f"exiting with {int(instances)} instances")

"""The command line: light to start, one clear line and exit code 2 for bad input, nothing left behind."""

import os
import signal
import subprocess
import sys
import time

import pytest

from tests.conftest import REPO_ROOT, sigint_as_in_a_terminal

ONESHOT = [sys.executable, "-m", "oneshot_lerobot.cli"]


def _run(*args, timeout=120):
    env = {**os.environ, "MUJOCO_GL": "egl"}
    return subprocess.run([*ONESHOT, *args], capture_output=True, text=True, timeout=timeout, cwd=REPO_ROOT, env=env)


def test_help_imports_no_heavy_module():
    code = (
        "import sys\n"
        "from oneshot_lerobot.cli import main\n"
        "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
        "try:\n    main(['record', '--help'])\nexcept SystemExit:\n    pass\n"
        "heavy = [m for m in ('mujoco', 'torch', 'lerobot', 'cv2', 'rosbags') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO_ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "record" in proc.stdout and "demo" in proc.stdout


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["--balls", "0"], "n_balls=0"),
        (["--radius", "-0.001"], "radius must be > 0"),
        (["--source-xy", "0.6,0.1"], "does not fit on the"),
        (["--source-xy", "oops"], "is not 'X,Y'"),
        (["--format", "zip"], "invalid choice"),  # argparse's own error: one line too, no usage block
        (["--width", "0"], "at least 16x16 pixels"),  # a 0 is refused, not taken for the default
    ],
)
def test_bad_settings_one_line_exit_2(tmp_path, args, fragment):
    out = tmp_path / "x.bag"
    proc = _run("record", "--out", str(out), "--quiet", *args)
    assert proc.returncode == 2
    (line,) = proc.stderr.strip().splitlines()
    assert fragment in line
    assert "Traceback" not in proc.stderr
    assert not out.exists()


def test_existing_output_refused(tmp_path):
    out = tmp_path / "mine.bag"
    out.write_text("keep me")
    proc = _run("record", "--out", str(out), "--quiet", "--balls", "10")
    assert proc.returncode == 2
    assert "--overwrite" in proc.stderr and "Traceback" not in proc.stderr
    assert out.read_text() == "keep me"


def test_ctrl_c_leaves_no_partial_bag(tmp_path):
    out = tmp_path / "demo"
    env = {**os.environ, "MUJOCO_GL": "egl"}
    proc = subprocess.Popen([*ONESHOT, "record", "--out", str(out), "--format", "mcap", "--quiet", "--balls", "30"],
                            cwd=REPO_ROOT, env=env, preexec_fn=sigint_as_in_a_terminal, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and not any(".partial" in p.name for p in tmp_path.iterdir()):
        time.sleep(0.05)
    assert any(".partial" in p.name for p in tmp_path.iterdir()), "the recording never started"
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("verb", [
    ["replay", "--dataset", "DIR", "--out", "OUT"],
    ["self-eval", "--policy", "DIR", "--out", "OUT"],
    ["coach", "--policy", "DIR", "--out", "OUT", "--goal-g", "50"],
    ["convert", "DIR/x.bag", "--recipe", "twin_kinect.yaml", "--out", "OUT"],
])
def test_workers_0_is_refused_by_every_verb_that_runs_jobs(tmp_path, verb):
    """`--workers 0` is one line and exit 2 everywhere (`oneshot eval` refused it; the others ran it as the default)."""
    args = [a.replace("DIR", str(tmp_path)).replace("OUT", str(tmp_path / "out")) for a in verb]
    proc = _run(*args, "--workers", "0")
    assert proc.returncode == 2
    (line,) = proc.stderr.strip().splitlines()
    assert "--workers 0: must be at least 1" in line
    assert not (tmp_path / "out").exists()


def test_a_caught_ctrl_c_exits_130_even_after_it_passed_through_a_nested_pyrun_string():
    """CPython marks a KeyboardInterrupt unhandled when it ever left a nested `PyRun_String` (pybind11's `py::exec`,
    used by MuJoCo's callbacks module), caught or not, and then exits by killing itself with SIGINT: CI saw
    returncode -2 from `oneshot coach` after it had printed its interrupted line. The entry point exits 130."""
    script = (
        "import ctypes, sys\n"
        "import oneshot_lerobot.cli as cli\n"
        "run_string = ctypes.pythonapi.PyRun_String\n"
        "run_string.restype = ctypes.py_object\n"
        "run_string.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.py_object, ctypes.py_object]\n"
        "build = cli.build_parser\n"
        "def build_parser():\n"
        "    parser = build()\n"
        "    for action in parser._subparsers._group_actions:\n"
        "        action.choices['inspect'].set_defaults(func=lambda args: run_string(b'raise KeyboardInterrupt', 257,"
        " {}, {}))\n"
        "    return parser\n"
        "cli.build_parser = build_parser\n"
        "sys.argv = ['oneshot', 'inspect', 'anything']\n"
        "cli.run()\n"
    )

    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=REPO_ROOT,
                          preexec_fn=sigint_as_in_a_terminal, timeout=120)
    assert proc.returncode == 130, (proc.returncode, proc.stderr[-2000:])
    assert "interrupted" in proc.stderr

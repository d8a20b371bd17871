"""xatlas under stress (issue 31): awkward meshes unwrapped again and again while other threads
cast rays, in a child process so that a crash in native code fails this test, not the run."""
import os
import subprocess
import sys


def test_awkward_meshes_unwrap_again_and_again_without_a_crash():
    script = os.path.join(os.path.dirname(__file__), "unwrap_stress.py")
    run = subprocess.run([sys.executable, script, "25", "0"], capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, (run.returncode, run.stderr[-3000:])   # < 0: a signal
    lines = dict(l.split(": ", 1) for l in run.stdout.splitlines() if ": " in l)
    assert run.stdout.strip().endswith("ok")
    # Every kind gets an atlas, except the strip too thin for xatlas: refused by message.
    assert lines.pop("slivers") == "refused"
    assert all("x" in v for v in lines.values()), lines

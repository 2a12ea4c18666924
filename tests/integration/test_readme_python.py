"""The README's Python install lines, run as written (bash, in a folder holding a copy of
client/python): the venv is made, pip installs the package offline, and it imports; the
copy's build output stays in the copy (the source tree is not touched)."""
import os
import shutil
import subprocess
import sys
import tempfile

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_readme_python")


def readme_lines():
    """The indented lines of the block after the README's "Install it into a venv"."""
    with open(os.path.join(kxtest.SOURCE, "README.md")) as f:
        text = f.read()
    at = text.index("Install it into a venv")
    lines, started = [], False
    for line in text[at:].splitlines()[1:]:
        if line.startswith("    ") and line.strip():
            started = True
            lines.append(line.strip())
        elif started:
            break
    return lines


@R.test
def test_readme_install_lines():
    """each README line exits 0; the last imports kimodo_export from the venv"""
    lines = readme_lines()
    log("README lines: %s" % lines)
    check(len(lines) >= 3 and "venv" in lines[0] and "pip install" in lines[1],
          "the README's install block changed shape: %s", lines)
    tmp = tempfile.mkdtemp(prefix="kx-readme-")
    try:
        shutil.copytree(os.path.join(kxtest.SOURCE, "client", "python"),
                        os.path.join(tmp, "client", "python"),
                        ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
        env = {k: v for k, v in os.environ.items() if not k.startswith("PIP_")}
        env.pop("PYTHONPATH", None)
        env["PIP_CONFIG_FILE"] = os.devnull
        for line in lines:
            p = subprocess.run(["bash", "-c", line], cwd=tmp, env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True, timeout=600)
            log("$ %s -> %d %s" % (line, p.returncode, p.stdout.strip()[-300:]))
            check_equal(p.returncode, 0, "exit status of %r" % line)
        p = subprocess.run([os.path.join(tmp, ".venv", "bin", "python3"), "-m", "kimodo_export",
                            "--version"], cwd="/", env=env, stdout=subprocess.PIPE, text=True)
        check_equal(p.stdout, "kimodo_export 0.1.0\n", "the installed CLI's version")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(R.run())

"""The package's shape as users meet it: every script under training/ answers --help, the console commands
resolve to the same mains, and a script's module is imported once (no second copy as __main__)."""
import importlib.metadata
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCRIPTS = sorted(p.stem for p in (ROOT / "training").glob("*.py") if p.stem != "__init__")


def test_every_script_is_thin_and_answers_help():
    assert len(SCRIPTS) == 12, SCRIPTS
    code = ("import runpy, sys; sys.argv = [{path!r}, '--help']\n"
            "try:\n    runpy.run_path({path!r}, run_name='__main__')\nexcept SystemExit as e:\n    assert not e.code\n"
            "copies = [n for n, m in list(sys.modules.items())\n"
            "          if getattr(m, '__file__', None) == {path!r} and not n.startswith('__')]\n"
            "assert copies == [], copies  # the script itself is never imported as a module\n")
    for name in SCRIPTS:
        path = str(ROOT / "training" / f"{name}.py")
        assert len(pathlib.Path(path).read_text().splitlines()) <= 12, f"{name}.py is not a thin script"
        out = subprocess.run([sys.executable, "-c", code.format(path=path)], capture_output=True, text=True,
                             cwd=ROOT, timeout=120)
        assert out.returncode == 0 and "usage:" in out.stdout, (name, out.stdout[-500:], out.stderr[-2000:])


def test_console_commands_resolve_to_the_scripts_mains():
    eps = {ep.name: ep for ep in importlib.metadata.entry_points(group="console_scripts")
           if ep.name.startswith("warp-cstr-")}
    if not eps:
        pytest.skip("the project is not installed (pip install -e .)")
    assert len(eps) == len(SCRIPTS) + 2  # and warp-cstr-simulate, warp-cstr-fetch-prices (warp_cstr)
    assert {"warp-cstr-simulate", "warp-cstr-fetch-prices"} <= set(eps)
    for name in SCRIPTS:
        command = "warp-cstr-" + name.replace("_", "-")
        assert command in eps, command
        thin = (ROOT / "training" / f"{name}.py").read_text()
        module = eps[command].value.split(":")[0]
        assert f"from {module} import main" in thin, (command, module)
        assert callable(eps[command].load())

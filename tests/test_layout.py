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
    assert len(SCRIPTS) == 15, SCRIPTS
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


def test_the_numeric_reference_ships_with_the_project_and_matches_the_code():
    """docs/spec.md, not a file users lack, is what the code and the README point to; its numbers are the code's."""
    from warp_cstr import constants as C
    from warp_cstr.plant import DEFAULT_SUBSTEPS

    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True).stdout.split()
    if not tracked:
        pytest.skip("not a git checkout")
    users_lack = "shared/" + "SPEC.md"  # (spelled apart: this file is tracked too)
    for name in tracked:
        path = ROOT / name
        if path.suffix in (".py", ".md", ".yaml", ".sh", ".toml") and path.is_file():
            assert users_lack not in path.read_text(errors="ignore"), name
    spec = (ROOT / "docs" / "spec.md").read_text()
    for text in (f"`V = {C.V:g}`", f"`k = {C.k:g} /h`", f"`N = {C.N:g}`", f"`T_f = {C.T_f:g}`", f"`T_c = {C.T_c:g}`",
                 f"`alpha_c = {C.alpha_c:.2e}`".replace("e-04", "e-4"), f"`F_ss = {C.F_ss:g}`", "`M = 1e4`", f"{DEFAULT_SUBSTEPS} substeps",
                 "cf7336a8b177a1f88f7a88b0656dcbb847172847150197d5c694fe6e1d0107d0", "| Koopman-SHAC | 0.90 | 0.0 | - |"):
        assert text in spec, text


def test_the_readme_says_how_to_install_the_cpu_and_the_cuda_torch_and_get_the_prices():
    readme = (ROOT / "README.md").read_text()
    assert "--index-url https://download.pytorch.org/whl/cpu" in readme and "CUDA build of torch" in readme
    assert "python -m warp_cstr.fetch" in readme and "doi.org/10.25832/time_series/2020-10-06" in readme

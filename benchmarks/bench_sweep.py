"""Throughput of SHAC runs through the sweep (Ray, one torch thread per run, as many runs at once as CPUs) against
the same runs one after another with two threads each, in one session. Prints a table and writes JSON.

    python benchmarks/bench_sweep.py [--runs 4] [--iterations 20] [--init-model runs/sysid/default/model.pt]

Both sides train the same short SHAC runs (defaults of configs/shac.yaml but `iterations`, no evaluation), each
in a fresh process or Ray worker, so that both pay the imports and the cached compilation once per run.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=int, default=4)
    p.add_argument("--iterations", type=int, default=20)
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--init-model", default="runs/sysid/default/model.pt")
    p.add_argument("--json", type=pathlib.Path, default=pathlib.Path("runs/bench/bench_sweep.json"))
    a = p.parse_intermixed_args(argv)
    if not pathlib.Path(a.init_model).is_file():
        sys.exit(f"bench_sweep: no Koopman-SI model at {a.init_model} (python training/sysid.py makes it)")
    init_model = str(pathlib.Path(a.init_model).resolve())
    overrides = [f"iterations={a.iterations}", f"num_envs={a.num_envs}", f"init_model={init_model}"]
    env_steps = a.runs * a.iterations * a.num_envs * 32  # horizon 32
    work = pathlib.Path(tempfile.mkdtemp(prefix="bench_sweep_"))

    t0 = time.perf_counter()
    for seed in range(a.runs):
        subprocess.run([sys.executable, str(ROOT / "training" / "shac.py"), "--seed", str(seed), "--name",
                        f"seq{seed}", f"out_dir={work / 'sequential'}", "threads=2", *overrides], cwd=ROOT,
                       check=True, stdout=subprocess.DEVNULL)
    sequential = time.perf_counter() - t0

    sweep_file = work / "bench.yaml"
    sweep_file.write_text(json.dumps({"name": "bench", "threads": 1, "evaluate": {"test": False, "rollout": False},
                                      "groups": [{"name": "shac", "algorithm": "shac", "seeds": a.runs,
                                                  "overrides": overrides}]}))
    t0 = time.perf_counter()
    subprocess.run([sys.executable, str(ROOT / "training" / "sweep.py"), str(sweep_file), "--runs-dir",
                    str(work / "runs"), "--results-dir", str(work / "results"), "--status-every", "600"], cwd=ROOT,
                   check=True, stdout=subprocess.DEVNULL)
    swept = time.perf_counter() - t0

    rows = {"sequential, 2 threads each": sequential, f"sweep, 1 thread each, {os.cpu_count()} at once": swept}
    print(f"{a.runs} SHAC runs x {a.iterations} iterations x {a.num_envs} environments x 32 h "
          f"({env_steps} environment steps), {os.cpu_count()} CPUs")
    print(f"{'mode':<36} {'wall [s]':>9} {'env-steps/s':>12}")
    for name, seconds in rows.items():
        print(f"{name:<36} {seconds:>9.1f} {env_steps / seconds:>12.0f}")
    ratio = sequential / swept
    print(f"throughput ratio sweep / sequential: {ratio:.2f} (goal >= 1.5)")
    a.json.parent.mkdir(parents=True, exist_ok=True)
    a.json.write_text(json.dumps({"runs": a.runs, "iterations": a.iterations, "num_envs": a.num_envs,
                                  "cpus": os.cpu_count(), "env_steps": env_steps, "seconds": rows,
                                  "ratio": ratio}, indent=2))
    print(f"wrote {a.json}")


if __name__ == "__main__":
    main()

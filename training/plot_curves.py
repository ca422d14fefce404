"""Learning curves of several runs: mean and standard deviation over the runs (seeds) of a TensorBoard scalar.

    python training/plot_curves.py runs/shac/default_seed* [--tag charts/avg_reward] [--smooth 10]
                                   [--out docs/figures/shac_learning_curve.png]

Also writes the curves as JSON beside the PNG.
"""
from __future__ import annotations

import argparse
import json
import pathlib

import numpy as np


def read_scalar(run_dir: pathlib.Path, tag: str) -> tuple[np.ndarray, np.ndarray]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir), size_guidance={"scalars": 0}).Reload()
    if tag not in acc.Tags()["scalars"]:
        raise SystemExit(f"plot_curves: {run_dir} has no scalar {tag!r} (has {', '.join(acc.Tags()['scalars'])})")
    events = {e.step: e.value for e in acc.Scalars(tag)}  # a resumed run rewrites steps: keep the last value
    steps = np.array(sorted(events))
    return steps, np.array([events[s] for s in steps])


def smooth(y: np.ndarray, window: int) -> np.ndarray:
    if window <= 1:
        return y
    kernel = np.ones(window) / window
    padded = np.concatenate([np.full(window - 1, y[0]), y])
    return np.convolve(padded, kernel, mode="valid")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", type=pathlib.Path)
    p.add_argument("--tag", default="charts/avg_reward")
    p.add_argument("--smooth", type=int, default=10, help="moving-average window in iterations")
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("docs/figures/shac_learning_curve.png"))
    p.add_argument("--title", default="SHAC, Koopman-eNMPC policy")
    a = p.parse_args(argv)
    curves = [read_scalar(r, a.tag) for r in a.runs]
    n = min(len(s) for s, _ in curves)
    steps = curves[0][0][:n]
    ys = np.stack([smooth(y[:n], a.smooth) for _, y in curves])
    mean, std = ys.mean(0), ys.std(0)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.plot(steps, mean, color="C0", label=f"mean over {len(curves)} run(s)")
    ax.fill_between(steps, mean - std, mean + std, color="C0", alpha=0.25, label="+- 1 std")
    ax.set_xlabel("iteration (one actor update)")
    ax.set_ylabel(f"{a.tag} (moving average {a.smooth})")
    ax.set_title(a.title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=150)
    a.out.with_suffix(".json").write_text(json.dumps(
        {"tag": a.tag, "smooth": a.smooth, "runs": [str(r) for r in a.runs], "steps": steps.tolist(),
         "mean": mean.tolist(), "std": std.tolist()}))
    print(f"wrote {a.out} ({len(curves)} runs, {n} iterations)")


if __name__ == "__main__":
    main()

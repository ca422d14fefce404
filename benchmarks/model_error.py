"""How far a Koopman controller's model is off along its own closed loop: the model's open-loop prediction of the
bounded states h hours ahead from the true state, with the moves the controller really applied, against the plant
(a measurement of the model, not of speed; issue 37's "why": model error against the margins).

    python benchmarks/model_error.py CHECKPOINT [CHECKPOINT ...] [--window 2017-06-05T00..2017-07-02T23]
        [--penalty exact] [--mpc KEY=VALUE ...] [--hours 1 3 9] [--json runs/bench/model_error.json]

Each controller runs one episode over the window (the test episode's start: steady state, empty storage) on the
nominal plant with its MPC. At every hour t and for each h, the model encodes the true scaled state at t and steps
the applied hourly moves u_t .. u_(t+h-1), each held for its four quarter hours; the error is the prediction minus
the plant's scaled state at t + h, for each bounded state (scaled so that its bounds are -1 and +1: the QP's units,
in which a margin m keeps the plan within +-(1 - m)). Reported per state and h: the mean (bias), the rms, the 99th
percentile and the largest |error|. The default window is in the training season (no test price).
"""
from __future__ import annotations

import argparse
import json
import pathlib

import numpy as np
import torch

from training.evaluation.evaluate import controller_process, make_controller
from warp_cstr import CSTREnv, EnvConfig
from warp_cstr import grid as G
from warp_cstr.prices import resolve_prices


def closed_loop(kind: str, checkpoint: str, window: str, penalty: str, mpc: dict):
    """(scaled states [H + 1, n_x] at the hour ends, scaled moves [H, n_u], the controller's Koopman model, the
    process) of one episode over the window."""
    process = controller_process(kind, checkpoint, None)
    controller, _ = make_controller(kind, checkpoint, torch.float64, penalty, mpc or None, process)
    model = controller.policy.model
    hours = controller.policy.config.horizon_hours
    prices = resolve_prices("auto", window, horizon=hours)
    env = CSTREnv(1, prices, EnvConfig(process=process, horizon_hours=hours), mode="test", seed=0)
    plant = env.process
    obs = env.observation()
    xs, us = [obs[0, :plant.n_x].clone()], []
    for _ in range(env.episode_length):
        with torch.no_grad():
            u = controller(obs)
        obs, _, _, info = env.step(u)
        us.append(info["u"][0].clone())
        xs.append(info["true_obs"][0, :plant.n_x].clone())
    u_scaled = plant.scale_u(torch.stack(us))
    return torch.stack(xs), u_scaled, model, plant


def prediction_errors(x: torch.Tensor, u: torch.Tensor, model, plant, hours: list[int]) -> dict[int, np.ndarray]:
    """{h: errors [T, n_bounded]}: the model's h-hour prediction from x[t] with u[t .. t+h-1] minus x[t + h]."""
    idx = list(plant.constrained_states)
    out = {}
    with torch.no_grad():
        for h in hours:
            T = x.shape[0] - 1 - h + 1
            if T <= 0:
                continue
            moves = torch.stack([u[t:t + h] for t in range(T)])  # [T, h, n_u]
            quarters = moves.repeat_interleave(G.N_QUARTERS, 1)  # each hourly move for its four quarter hours
            pred = model.decode(model.rollout_latent(model.encode(x[:T]), quarters)[:, -1])
            out[h] = (pred[:, idx] - x[h:h + T, idx]).numpy()
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoints", nargs="+")
    p.add_argument("--controller", default="shac", help="the kind (shac, ppo, si): how the files are loaded")
    p.add_argument("--window", default="2017-06-05T00..2017-07-02T23")
    p.add_argument("--penalty", default="exact")
    p.add_argument("--mpc", nargs="*", default=[], metavar="KEY=VALUE")
    p.add_argument("--hours", type=int, nargs="+", default=[1, 3, 9])
    p.add_argument("--json", type=pathlib.Path, default=pathlib.Path("runs/bench/model_error.json"))
    a = p.parse_args()
    mpc = dict(kv.split("=", 1) for kv in a.mpc)
    mpc = {k: float(v) if k.startswith("backoff") else v for k, v in mpc.items()}
    rows = []
    print(f"{'controller':<48} {'state':<6} {'h':>3} {'bias':>8} {'rms':>8} {'p99':>8} {'max':>8}")
    for ckpt in a.checkpoints:
        x, u, model, plant = closed_loop(a.controller, ckpt, a.window, a.penalty, mpc)
        names = [plant.states[i].name for i in plant.constrained_states]
        for h, e in prediction_errors(x, u, model, plant, a.hours).items():
            for j, name in enumerate(names):
                err = e[:, j]
                row = {"checkpoint": ckpt, "process": plant.name, "state": name, "hours_ahead": h,
                       "bias": float(err.mean()), "rms": float(np.sqrt((err ** 2).mean())),
                       "p99_abs": float(np.percentile(np.abs(err), 99)), "max_abs": float(np.abs(err).max()),
                       "n": int(err.size)}
                rows.append(row)
                print(f"{ckpt:<48} {name:<6} {h:>3} {row['bias']:>8.4f} {row['rms']:>8.4f} {row['p99_abs']:>8.4f} "
                      f"{row['max_abs']:>8.4f}", flush=True)
    a.json.parent.mkdir(parents=True, exist_ok=True)
    a.json.write_text(json.dumps({"window": a.window, "penalty": a.penalty, "mpc": mpc, "rows": rows}, indent=1))
    print(f"wrote {a.json}")


if __name__ == "__main__":
    main()

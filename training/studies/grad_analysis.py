"""Policy-gradient analysis (SPEC section 7, the paper's argument for SHAC): with the policy fixed at the
Koopman-SI model, fit each algorithm's critic to it, record `num_gradients` policy gradients per algorithm and
report how well their directions agree (average pairwise cosine similarity; the paper: PPO 0.22, SHAC 0.94).

    python training/grad_analysis.py [--num-gradients 100] [--fit-iterations 50] [--num-envs 64] [--seed 0]
                                     [--model runs/sysid/default/model.pt] [--out runs/grad_analysis]
                                     [--set KEY=VALUE ...] [--shac-set ...] [--ppo-set ...] [--freeze-critic]
                                     [--horizon H]
    python training/grad_analysis.py --resummarise DIR [DIR ...]     # the statistics again, from gradients.npz

Each gradient is with respect to the Koopman model's parameters (encoder, A, B, C) and uses as many transitions
for both algorithms (num_envs x horizon = rollout_steps = 2048 by default):
  SHAC: the actor-loss gradient of one window, -(sum_i gamma^i r_i + gamma^h V'(s_h)) / (h N), back through the
        MPC layer and the Warp plant (training/shac.py's rollout);
  PPO:  the gradient of SB3's clipped surrogate over one rollout at the rollout's own parameters (ratio 1):
        -mean(A_hat grad log pi), with GAE advantages from the fitted critic, normalised over the rollout.
The critics are fitted with the policy fixed: `fit_iterations` windows (rollouts) first, and one more fit after
every recorded gradient (none with --freeze-critic, so that every gradient sees the same critic). --set passes
config overrides to both algorithms (e.g. env.alpha=2.5e-5), --shac-set and --ppo-set to one; --horizon H runs
SHAC with windows of H hours and 2048 / H environments (the same transitions per gradient). Writes
grad_analysis.json, the gradients (gradients.npz, one [n, P] array per algorithm) and a histogram of the pairwise
similarities (grad_analysis.png). Besides the mean pairwise cosine, grad_analysis.json holds how heavy-tailed the
gradients are (tail_statistics: the largest tenth by norm, its share of the summed squared norms and its agreement
with the rest).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import time

import numpy as np
import torch

from training.agents.ppo import PPOConfig, PPOTrainer
from training.agents.shac import SHAC, SHACConfig
from training.common.progress import Progress
from training.common.run_config import load_run
from training.models.koopman import KoopmanModel
from warp_cstr.config import ConfigError
from warp_cstr.interrupt import exit_on_interrupt
from warp_cstr.prices import resolve_prices

PAPER = {"ppo": 0.22, "shac": 0.94}


def pairwise_cosine(G: torch.Tensor) -> torch.Tensor:
    """G [n, P] -> the n (n - 1) / 2 cosine similarities of distinct pairs of rows."""
    if G.ndim != 2 or G.shape[0] < 2:
        raise ValueError(f"need at least two gradients as rows of a matrix, got shape {list(G.shape)}")
    norms = torch.linalg.vector_norm(G, dim=1, keepdim=True)
    if (norms == 0).any():
        raise ValueError("a gradient is zero: its direction is undefined")
    U = G / norms
    i, j = torch.triu_indices(G.shape[0], G.shape[0], offset=1)
    return ((U @ U.T)[i, j]).clamp(-1.0, 1.0)


def _flat_grad(loss: torch.Tensor, params) -> torch.Tensor:
    return torch.cat([g.reshape(-1) for g in torch.autograd.grad(loss, params)])


def shac_gradients(model: KoopmanModel, n: int, fit_iterations: int, overrides: list[str], log=print,
                   freeze_critic: bool = False) -> torch.Tensor:
    rc, cfg = load_run(SHACConfig, None, overrides)
    trainer = SHAC(cfg, model, resolve_prices(rc.prices, "train", log), log)
    timers = dict.fromkeys(("qp_forward", "simulation", "backward", "critic"), 0.0)
    with Progress(fit_iterations, "shac: critic fit", "windows") as bar:
        for _ in range(fit_iterations):
            with torch.no_grad():
                _, w = trainer.rollout(timers)
            stats = trainer.update_critic(w, timers)
            bar.update(note=f"loss {stats['critic_loss']:.3e}")
    params = list(trainer.model.parameters())
    grads = []
    with Progress(n, "shac: gradients", "") as bar:
        for _ in range(n):
            actor_loss, w = trainer.rollout(timers)
            grads.append(_flat_grad(actor_loss, params))
            if not freeze_critic:
                trainer.update_critic(w, timers)
            bar.update()
    return torch.stack(grads)


def ppo_gradients(model: KoopmanModel, n: int, fit_iterations: int, overrides: list[str], log=print,
                  freeze_critic: bool = False, critic_epochs: int = 10) -> torch.Tensor:
    rc, cfg = load_run(PPOConfig, None, overrides, "runs/ppo")
    # (writes nothing: no run, no callback)
    trainer = PPOTrainer(cfg, model, resolve_prices(rc.prices, "train", log), pathlib.Path(rc.out_dir), log)
    algo, policy = trainer.algo, trainer.policy
    _, callback = algo._setup_learn(cfg.total_timesteps, callback=None)
    buf = algo.rollout_buffer
    critic_opt = torch.optim.Adam(policy.value_net.parameters(), lr=cfg.critic_lr or cfg.learning_rate)

    def collect():
        algo.collect_rollouts(algo.env, callback, buf, n_rollout_steps=algo.n_steps)
        obs = torch.as_tensor(buf.observations.reshape(-1, buf.observations.shape[-1]), dtype=torch.float64)
        return obs

    def fit_critic(obs):
        policy.value_net.obs_rms.update(obs)
        returns = torch.as_tensor(buf.returns.reshape(-1), dtype=torch.float64)
        g = torch.Generator().manual_seed(len(obs))
        for _ in range(critic_epochs):
            perm = torch.randperm(len(obs), generator=g)
            for b in range(0, len(obs), cfg.batch_size):
                idx = perm[b:b + cfg.batch_size]
                loss = ((policy.value_net(obs[idx]) - returns[idx]) ** 2).mean()
                critic_opt.zero_grad(set_to_none=True)
                loss.backward()
                critic_opt.step()
        return float(loss.detach())

    with Progress(fit_iterations, "ppo: critic fit", "rollouts") as bar:
        for _ in range(fit_iterations):
            bar.update(note=f"loss {fit_critic(collect()):.3e}")
    params = list(policy.koopman.parameters())
    grads = []
    bar = Progress(n, "ppo: gradients", "")
    for _ in range(n):
        obs = collect()
        actions = torch.as_tensor(buf.actions.reshape(-1, 2), dtype=torch.float64)
        adv = torch.as_tensor(buf.advantages.reshape(-1), dtype=torch.float64)
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        g = torch.zeros(sum(p.numel() for p in params), dtype=torch.float64)
        for b in range(0, len(obs), cfg.batch_size):  # in minibatches (memory); the sum is the full gradient
            sl = slice(b, b + cfg.batch_size)
            _, log_prob, _ = policy.evaluate_actions(obs[sl], actions[sl])
            # at the rollout's own parameters the ratio is 1 and unclipped: -mean(A ratio) has the gradient
            # -mean(A grad log pi)
            ratio = torch.exp(log_prob - log_prob.detach())
            g += _flat_grad(-(adv[sl] * ratio).sum() / len(obs), params)
        grads.append(g)
        if not freeze_critic:
            fit_critic(obs)
        bar.update()
    bar.close()
    return torch.stack(grads)


TAIL = 0.1  # the share of gradients, the largest by norm, that tail_statistics sets apart


def tail_statistics(G: torch.Tensor) -> dict:
    """How much the largest gradients (the top TAIL by norm) weigh and whether they point like the others: long
    windows back through the plant and the MPC give heavy-tailed SHAC gradients (docs/results.md)."""
    norms = torch.linalg.vector_norm(G, dim=1)
    large = torch.zeros(len(G), dtype=torch.bool)
    large[torch.topk(norms, max(1, round(TAIL * len(G)))).indices] = True  # (ties: still exactly that many)
    unit = G / norms[:, None]
    rest = int((~large).sum())
    return {"grad_norm_median": float(norms.median()), "grad_norm_max_over_median": float(norms.max() / norms.median()),
            "tail_share_of_squared_norm": float((norms[large] ** 2).sum() / (norms ** 2).sum()),
            "mean_pairwise_cosine_without_tail": float(pairwise_cosine(G[~large]).mean()) if rest >= 2 else None,
            "mean_cosine_tail_to_rest": float((unit[large] @ unit[~large].T).mean()) if rest >= 1 else None}


def summarise(G: torch.Tensor) -> dict:
    cos = pairwise_cosine(G)
    return {"mean_pairwise_cosine": float(cos.mean()), "std_pairwise_cosine": float(cos.std()),
            "num_gradients": G.shape[0], "grad_norm_mean": float(torch.linalg.vector_norm(G, dim=1).mean()),
            "cosine_of_mean_direction": float(torch.nn.functional.cosine_similarity(G, G.mean(0, keepdim=True)).mean()),
            **tail_statistics(G), "pairwise": cos.tolist()}


def print_table(results: dict, log=print) -> None:
    log(f"{'algorithm':<10} {'mean pairwise cosine':>21} {'std':>6} {'paper':>6} {'|grad| median':>14} "
        f"{'max/median':>11} {'top 10 % of |g|^2':>18} {'cosine w/o top 10 %':>20}")
    for algo, r in results.items():
        log(f"{algo:<10} {r['mean_pairwise_cosine']:>21.3f} {r['std_pairwise_cosine']:>6.3f} {PAPER[algo]:>6.2f} "
            f"{r['grad_norm_median']:>14.3e} {r['grad_norm_max_over_median']:>11.1f} "
            f"{r['tail_share_of_squared_norm']:>18.2f} "
            f"{'-' if r['mean_pairwise_cosine_without_tail'] is None else format(r['mean_pairwise_cosine_without_tail'], '.3f'):>20}")


def resummarise(folder: pathlib.Path) -> dict:
    """Recompute a finished analysis' statistics from its gradients.npz (e.g. after new statistics were added) and
    write them into its grad_analysis.json."""
    path = folder / "grad_analysis.json"
    if not path.is_file() or not (folder / "gradients.npz").is_file():
        raise FileNotFoundError(f"{folder}: needs grad_analysis.json and gradients.npz (written by grad_analysis.py)")
    blob = json.loads(path.read_text())
    with np.load(folder / "gradients.npz") as z:
        for algo in z.files:
            fresh = {k: v for k, v in summarise(torch.from_numpy(z[algo])).items() if k != "pairwise"}
            blob["results"][algo] = {**blob["results"].get(algo, {}), **fresh}
    path.write_text(json.dumps(blob, indent=2))
    return blob["results"]


def plot(path: pathlib.Path, results: dict) -> None:
    import matplotlib  # (lazy: slow to import, and only the figures need it)
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for algo, r in results.items():
        ax.hist(r["pairwise"], bins=50, range=(-1, 1), alpha=0.6,
                label=f"{algo.upper()}: mean {r['mean_pairwise_cosine']:.2f} (paper {PAPER[algo]})")
    ax.set_xlabel("pairwise cosine similarity of policy gradients")
    ax.set_ylabel("pairs")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run(model_path: str, num_gradients: int, fit_iterations: int, overrides: dict[str, list[str]], algorithms,
        out: pathlib.Path, log=print, freeze_critic: bool = False) -> dict:
    """Record and summarise the gradients of each algorithm; `overrides` holds config overrides per algorithm."""
    results, gradients = {}, {}
    for algo in algorithms:
        t0 = time.perf_counter()
        model = KoopmanModel.load(model_path)  # the fixed policy (never updated)
        fn = shac_gradients if algo == "shac" else ppo_gradients
        G = gradients[algo] = fn(model, num_gradients, fit_iterations, overrides.get(algo, []), log, freeze_critic)
        results[algo] = summarise(G)
        results[algo]["seconds"] = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    blob = {"model": model_path, "fit_iterations": fit_iterations, "freeze_critic": freeze_critic,
            "overrides": overrides, "paper": PAPER,
            "results": {k: {kk: vv for kk, vv in v.items() if kk != "pairwise"} for k, v in results.items()}}
    (out / "grad_analysis.json").write_text(json.dumps(blob, indent=2))
    np.savez(out / "gradients.npz", **{k: G.numpy() for k, G in gradients.items()})  # [n, P] per algorithm
    plot(out / "grad_analysis.png", results)
    return results


@exit_on_interrupt("grad_analysis", "nothing was written")
def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default="runs/sysid/default/model.pt")
    p.add_argument("--num-gradients", type=int, default=100)
    p.add_argument("--fit-iterations", type=int, default=50)
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--algorithms", nargs="+", choices=("shac", "ppo"), default=["shac", "ppo"])
    p.add_argument("--prices", default="auto")
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/grad_analysis"))
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="config overrides for both algorithms")
    p.add_argument("--shac-set", nargs="*", default=[], metavar="KEY=VALUE")
    p.add_argument("--ppo-set", nargs="*", default=[], metavar="KEY=VALUE")
    p.add_argument("--freeze-critic", action="store_true", help="no critic fit between the recorded gradients")
    p.add_argument("--horizon", type=int, default=None,
                   help="SHAC's window h, with num_envs * 32 / h environments (the same transitions per gradient)")
    p.add_argument("--resummarise", nargs="+", type=pathlib.Path, default=None, metavar="DIR",
                   help="recompute the statistics of finished analyses from their gradients.npz; runs nothing")
    a = p.parse_intermixed_args(argv)
    if a.resummarise:
        for folder in a.resummarise:
            try:
                results = resummarise(folder)
            except FileNotFoundError as e:
                raise SystemExit(f"grad_analysis: {e}")
            print(folder)
            print_table(results)
        return
    if a.num_gradients < 2 or a.fit_iterations < 0 or a.num_envs < 1:
        raise SystemExit("grad_analysis: need --num-gradients >= 2, --fit-iterations >= 0, --num-envs >= 1")
    if a.horizon is not None and (a.horizon < 1 or (a.num_envs * 32) % a.horizon):
        raise SystemExit(f"grad_analysis: --horizon must divide num_envs * 32 = {a.num_envs * 32}")
    if not pathlib.Path(a.model).is_file():
        raise SystemExit(f"grad_analysis: no Koopman-SI model at {a.model} (python training/sysid.py makes it)")
    common = [f"seed={a.seed}", f"prices={a.prices}", *a.set]
    shac = [f"num_envs={a.num_envs}"] if a.horizon is None else [f"horizon={a.horizon}",
                                                                  f"num_envs={a.num_envs * 32 // a.horizon}"]
    overrides = {"shac": shac + common + a.shac_set,
                 "ppo": [f"num_envs={a.num_envs}", f"rollout_steps={a.num_envs * 32}"] + common + a.ppo_set}
    try:
        results = run(a.model, a.num_gradients, a.fit_iterations, overrides, a.algorithms, a.out,
                      freeze_critic=a.freeze_critic)
    except (ConfigError, ValueError) as e:
        raise SystemExit(f"grad_analysis: {e}")
    print_table(results)
    print(f"in {sum(r['seconds'] for r in results.values()):.0f} s; wrote {a.out}/grad_analysis.json and grad_analysis.png")


if __name__ == "__main__":
    main()

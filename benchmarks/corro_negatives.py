"""Why does CORRO's contrastive encoder stay at chance? Its negatives and its inputs, measured on a cell's data.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/corro_negatives.py RUN_DIR [--arms cvae reward relabel ...]
        [--steps 5000] [--log-every 500] [--json OUT] [KEY=VALUE ...]

``RUN_DIR`` is a CORRO cell; its ``config.yaml`` gives the data (override ``data_dir=...`` where they live
elsewhere) and the encoder stage's settings (``model.corro.*``: encoder sizes, z, batch, learning rate, τ, the
number of negatives). Three things are measured:

1. **The task information a transition carries**: every transition's reward *relabelled* to every training
   task (the family's reward function on the transition's own (s, a, s'); see :func:`relabel_rewards`), and
   the spread of those rewards across the tasks at one transition (``reward_spread_tasks``), beside the
   data's own reward spread. This is what the negatives should imitate: the reference's CVAE is there to
   produce "the same (s, a) under another task".
2. **The cell's negatives** (a generative cell: its frozen CVAE, read from the checkpoint): the spread of the
   16 negatives' rewards at one (s, a) against (1); the share of them inside the tasks' range at that
   transition; the RMSE of their s' to the true s' against the data's s' spread (the dynamics are the same for
   every task in these families, so any error in s' tells a negative from a real transition without telling
   tasks apart); and the CVAE's posterior KL per latent dimension (the dimensions it uses). Beside them the
   **cell's encoder** (``RUN_DIR``'s checkpoint): the spread of its unit codes over transitions, and how much
   of its pre-normalisation output lies along one direction — a code that is one direction for every input is
   the collapse the loss ln(1 + n) measures.
3. **Arms**: a fresh encoder (the cell's architecture, initialised with the cell's seed) trained ``--steps``
   by CORRO's own contrastive step (:func:`lpdt.methods.context.corro.contrastive_step`: the same queries,
   positives, loss and τ) with other negatives:

   - ``cvae``: the cell's frozen CVAE (the cell's own negatives: the control, which should reproduce the cell);
   - ``reward``: reward randomisation, r + N(0, ``model.corro.reward_std``²) (the reference's other option);
   - ``relabel``: the query's own (s, a, s') with the rewards of ``negatives_n`` other training tasks drawn
     uniformly (the negatives a perfect CVAE would draw: the oracle);
   - ``cvae-std``, ``reward-std``, ``relabel-std``: the same with every encoder input standardised per dimension by the
     training data's mean and std (``model.corro.inputs=standardised``: the encoder's own buffers, set as the
     learner sets them): the reference feeds raw states, and a Cheetah observation holds the torso's x position
     (metres from the start) and joint velocities of several units beside rewards of about 1.

   Each arm records the loss every ``--log-every`` steps, its mean over the last 10 % against ln(1 + n), and
   what its codes know: each held transition (20 a task) assigned to the training task whose mean code is
   nearest by cosine (accuracy against chance 1 / n_tasks), and the between-task spread of the mean codes
   against the within-task spread.

A diagnosis at a small budget, not a method: where ``relabel`` leaves chance and ``cvae`` does not, the CVAE's
negatives are what keeps the encoder at chance; where no arm does, the encoder's inputs or its budget.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch

from lpdt.config import make_config, to_dict
from lpdt.data.arrays import to_torch
from lpdt.envs.cheetah import CTRL_COST
from lpdt.methods.context.common import ActionMap, TransitionTable
from lpdt.methods.context.corro import contrastive_step, transition_scale
from lpdt.methods.context.corro_model import TransitionCVAE, TransitionEncoder, reward_randomisation_negatives
from lpdt.runs import load_run, read_metrics, read_run_config
from lpdt.train.loop import load_training_data
from lpdt.utils import atomic_write_text

ARMS = ("cvae", "reward", "relabel", "cvae-std", "reward-std", "relabel-std")
CHEETAH_X = 17  # the torso's x position in a Cheetah observation (lpdt.envs.cheetah: qpos[1:], qvel, torso xpos)
CHEETAH_DT = 0.05  # 5 MuJoCo steps of 0.01 s: v = (x' - x) / dt is the velocity the reward saw


def relabel_rewards(family: str, obs: np.ndarray, act: np.ndarray, next_obs: np.ndarray,
                    vectors: np.ndarray) -> np.ndarray:
    """Each transition's reward under each task, from (s, a, s') alone: ``obs, next_obs [B, obs]``, ``act [B, act]``
    (the env's units), ``vectors [K, k]`` (the tasks' ``sac_task_vector``) -> ``[B, K]``.

    The families' rewards (``lpdt.envs``): Point-robot ``-||s' - goal||``; Cheetah-vel ``-|v - v*| - ctrl`` and
    Cheetah-dir ``d·v - ctrl``, ``v = (x' - x) / dt`` from the torso's x, ``ctrl = 0.05·||a||²``. On the own task
    it must give back the stored reward (the script reports the largest error). Raises ``ValueError`` for
    another family."""
    obs, act, next_obs = (np.asarray(x, np.float64) for x in (obs, act, next_obs))
    if family == "point_robot":
        return -np.linalg.norm(next_obs[:, None, :2] - vectors[None, :, :2], axis=-1)
    if family in ("cheetah_vel", "cheetah_dir"):
        v = (next_obs[:, CHEETAH_X] - obs[:, CHEETAH_X]) / CHEETAH_DT  # [B]
        ctrl = CTRL_COST * np.square(act).sum(-1)  # [B]
        t = vectors[None, :, 0]  # [1, K]
        run = -np.abs(v[:, None] - t) if family == "cheetah_vel" else v[:, None] * t
        return run - ctrl[:, None]
    raise ValueError(f"relabel_rewards knows point_robot, cheetah_vel and cheetah_dir, not {family!r}; add its "
                     "reward function here to relabel it")


def relabel_negatives(family: str, amap: ActionMap, vectors: np.ndarray, q: dict[str, torch.Tensor],
                      task: np.ndarray, n: int, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """The ``relabel`` arm's negatives: each query's own (s, a, s') with the rewards of ``n`` training tasks
    other than its own, drawn uniformly with replacement (``task [B]``: the queries' task indices into
    ``vectors [K, k]``; ``q``'s actions in the networks' units) -> ``r_neg [B, n, 1]``, ``s2_neg [B, n, obs]``."""
    other = torch.randint(len(vectors) - 1, (len(task), n), generator=gen)
    other = other + (other >= torch.as_tensor(task)[:, None]).long()  # [B, n]: skips the query's own task
    rel = relabel_rewards(family, q["obs"].numpy(), amap.to_env(q["act"].numpy()), q["next_obs"].numpy(),
                          vectors)  # [B, K]
    r = torch.as_tensor(rel).gather(1, other).to(q["obs"].dtype).unsqueeze(-1)  # [B, n, 1]
    return r, q["next_obs"].unsqueeze(1).expand(-1, n, -1)


def code_knowledge(encoder, table: TransitionTable, rng: np.random.Generator, per_task: int = 20) -> dict[str, float]:
    """What unit codes tell about the task: nearest-mean-code task accuracy of ``per_task`` held transitions a
    task (mean codes over up to 2,000 other transitions a task), and between- against within-task spread."""
    means, held = [], []
    with torch.no_grad():
        for i in range(len(table.tasks)):
            fit = to_torch(table.draw(i, min(2000, table.size(i)), rng), torch.device("cpu"))
            z = encoder(fit["obs"], fit["act"], fit["rew"], fit["next_obs"])  # [N, z]
            means.append(z.mean(0))
            h = to_torch(table.draw(i, per_task, rng), torch.device("cpu"))
            held.append(encoder(h["obs"], h["act"], h["rew"], h["next_obs"]))  # [per_task, z]
        m = torch.stack(means)  # [T, z]
        within = float(torch.cat([(h - m[i]).norm(dim=-1) for i, h in enumerate(held)]).mean())
        between = float(torch.cdist(m, m).sum() / max(1, len(m) * (len(m) - 1)))
        codes = torch.cat(held)  # [T * per_task, z]
        truth = torch.arange(len(m)).repeat_interleave(per_task)
        pred = (torch.nn.functional.normalize(codes, dim=-1) @ torch.nn.functional.normalize(m, dim=-1).T).argmax(-1)
    return {"task_accuracy": float((pred == truth).float().mean()), "chance_accuracy": 1.0 / len(m),
            "between_task_distance": between, "within_task_distance": within,
            "code_std": float(codes.std(0).norm())}


def data_measures(fam, table: TransitionTable, amap: ActionMap, vectors: np.ndarray, cvae: TransitionCVAE | None,
                  n_neg: int, rng: np.random.Generator, n: int = 4096) -> dict[str, object]:
    """(1) and (2) of the module docstring on ``n`` pooled transitions."""
    b = table.pooled(n, rng)
    rew = b["rew"].reshape(n).astype(np.float64)  # [n]
    rel = relabel_rewards(fam.name, b["obs"], amap.to_env(b["act"]), b["next_obs"], vectors)  # [n, K]
    own_err = float(np.abs(rel[np.arange(n), b["task"]] - rew).max())
    out: dict[str, object] = {
        "transitions": n,
        "relabel_own_task_max_abs_error": own_err,
        "reward_std_data": float(np.std(rew)),
        "reward_spread_tasks": float(rel.std(1).mean()),
        "reward_range_tasks": float((rel.max(1) - rel.min(1)).mean()),
    }
    if cvae is not None:
        bt = to_torch(b, torch.device("cpu"))
        gen = torch.Generator().manual_seed(0)
        with torch.no_grad():
            r_neg, s2_neg = cvae.sample(bt["obs"], bt["act"], n_neg, generator=gen)  # [n, N, 1], [n, N, obs]
            mean, logvar = cvae.encode(bt["obs"], bt["act"], bt["rew"], bt["next_obs"])
        r_neg, s2_neg = r_neg[..., 0].double().numpy(), s2_neg.double().numpy()
        inside = (r_neg >= rel.min(1, keepdims=True) - 1e-6) & (r_neg <= rel.max(1, keepdims=True) + 1e-6)
        kl = (-0.5 * (1 + logvar - mean.pow(2) - logvar.exp())).mean(0)  # [latent]
        s2_std = b["next_obs"].std(0)  # [obs]
        rmse = np.sqrt(((s2_neg - b["next_obs"][:, None]) ** 2).mean((0, 1)))  # [obs]
        varies = s2_std > 1e-3  # dimensions the data move (Cheetah's torso y is always 0)
        out.update({
            "negatives_reward_spread": float(r_neg.std(1).mean()),
            "negatives_reward_inside_task_range": float(inside.mean()),
            "negatives_reward_abs_error_to_own": float(np.abs(r_neg - rew[:, None]).mean()),
            "negatives_next_obs_rmse": float(np.sqrt((rmse ** 2).mean())),
            "negatives_next_obs_rmse_over_data_std": float(np.mean(rmse[varies] / s2_std[varies])),
            "cvae_kl_per_latent": [round(float(x), 4) for x in kl],
        })
    return out


def cell_encoder_measures(encoder: TransitionEncoder, table: TransitionTable, rng: np.random.Generator,
                          n: int = 4096) -> dict[str, float]:
    """The cell's unit codes' spread and its pre-normalisation output's share along its mean direction."""
    b = to_torch(table.pooled(n, rng), torch.device("cpu"))
    with torch.no_grad():
        pre = encoder.net(torch.cat([b["obs"], b["act"], b["rew"].reshape(n, 1), b["next_obs"]], -1))  # [n, z]
        z = torch.nn.functional.normalize(pre, dim=-1)
        u = torch.nn.functional.normalize(pre.mean(0), dim=0)
        along = (pre @ u).pow(2).sum() / pre.pow(2).sum()
    return {"code_std": float(z.std(0).norm()), "pre_norm_share_along_mean_direction": float(along),
            "pre_norm_output_std": float(pre.std(0).norm())}


def train_arm(arm: str, cfg, fam, table: TransitionTable, amap: ActionMap, vectors: np.ndarray,
              cvae: TransitionCVAE | None, steps: int, log_every: int) -> dict[str, object]:
    """A fresh encoder trained ``steps`` by CORRO's contrastive step on the arm's negatives."""
    c = cfg.model.corro
    torch.manual_seed(cfg.train.seed)
    enc = TransitionEncoder(fam.obs_dim, fam.act_dim, c.encoder_hidden, c.z_dim, standardise=arm.endswith("-std"))
    if enc.standardise:  # model.corro.inputs=standardised: the same buffers, set as its learner sets them
        enc.set_input_scale(*(torch.from_numpy(x) for x in transition_scale(table)))
    kind = arm.removesuffix("-std")
    if kind == "cvae" and cvae is None:
        raise SystemExit(f"error: the {arm} arm needs a generative cell (model.corro.negatives=generative)")

    def negatives(q: dict[str, torch.Tensor], task: np.ndarray, n: int, gen: torch.Generator):
        if kind == "cvae":
            return cvae.sample(q["obs"], q["act"], n, generator=gen)
        if kind == "reward":
            return reward_randomisation_negatives(q["obs"], q["act"], q["rew"], q["next_obs"], n, std=c.reward_std,
                                                  generator=gen)
        return relabel_negatives(fam.name, amap, vectors, q, task, n, gen)

    model = SimpleNamespace(encoder=enc, cvae=cvae)  # what contrastive_step reads of a CORRO model
    opt = torch.optim.Adam(enc.parameters(), lr=c.encoder_lr)
    rng = np.random.default_rng(cfg.train.seed)
    curve, losses = [], []
    t0 = time.perf_counter()
    for step in range(1, steps + 1):
        loss = contrastive_step(model, table, c, rng, torch.device("cpu"), negatives_fn=negatives)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
        if step % log_every == 0:
            curve.append({"step": step, "contrastive_loss": float(np.mean(losses[-log_every:]))})
            print(f"  {arm} step {step}: loss {curve[-1]['contrastive_loss']:.4f}", flush=True)
    tail = losses[-max(1, steps // 10):]
    out = {"curve": curve, "final_loss": float(np.mean(tail)), "chance": float(np.log(1 + c.negatives_n)),
           "steps_per_s": steps / (time.perf_counter() - t0)}
    out.update(code_knowledge(enc, table, np.random.default_rng(1)))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("run", help="a CORRO cell (its config.yaml; its checkpoint for the cell's CVAE and encoder)")
    ap.add_argument("overrides", nargs="*", help="KEY=VALUE on the cell's config (e.g. data_dir=...)")
    ap.add_argument("--arms", nargs="*", default=list(ARMS), choices=ARMS)
    ap.add_argument("--steps", type=int, default=5000, help="contrastive steps an arm")
    ap.add_argument("--log-every", type=int, default=500)
    ap.add_argument("--json", type=Path, help="write the results here")
    a = ap.parse_args(argv)
    run = Path(a.run)
    cfg = read_run_config(run)
    if a.overrides:
        cfg = make_config(base=to_dict(cfg), overrides=a.overrides)
    if cfg.model.variant != "corro":
        print(f"error: {run} is a {cfg.model.variant!r} run; give a CORRO cell", file=sys.stderr)
        return 2
    c = cfg.model.corro
    data = load_training_data(cfg)
    fam = data.family
    amap = ActionMap(*fam.action_bounds(), units=c.actions)
    table = TransitionTable(data.episodes, data.tasks, amap)
    vectors = np.stack([fam.sac_task_vector(t) for t in data.tasks]).astype(np.float64)  # [n_train, k]
    cell_model = None
    try:
        cell_model, _, _ = load_run(run)
    except Exception as e:  # a cell without checkpoints: the cvae arms and the cell's encoder are skipped
        print(f"note: no checkpoint read from {run} ({e}); the cell's CVAE and encoder are not measured")
    cvae = cell_model.cvae if cell_model is not None else None
    enc_curve = [m["contrastive_loss"] for m in read_metrics(run / "metrics.jsonl") if "contrastive_loss" in m]
    results: dict[str, object] = {
        "run": str(run), "family": fam.name, "training_tasks": len(data.tasks),
        "transitions": int(sum(table.size(i) for i in range(len(data.tasks)))),
        "quality": cfg.train.quality, "ratio": cfg.train.ratio, "negatives": c.negatives,
        "cell_encoder_loss_last": enc_curve[-1] if enc_curve else None,
        "chance": float(np.log(1 + c.negatives_n)), "steps": a.steps, "torch_threads": torch.get_num_threads(),
        "data": data_measures(fam, table, amap, vectors, cvae, c.negatives_n, np.random.default_rng(0)),
        "arms": {},
    }
    if cell_model is not None:
        results["cell_encoder"] = cell_encoder_measures(cell_model.encoder, table, np.random.default_rng(0))
        results["cell_encoder"].update(code_knowledge(cell_model.encoder, table, np.random.default_rng(1)))
    print(json.dumps({k: v for k, v in results.items() if k != "arms"}, indent=1), flush=True)
    for arm in a.arms:
        if arm.startswith("cvae") and cvae is None:
            print(f"skip {arm}: no CVAE in {run}", flush=True)
            continue
        results["arms"][arm] = train_arm(arm, cfg, fam, table, amap, vectors, cvae, a.steps, a.log_every)
        r = results["arms"][arm]
        print(f"{arm}: final loss {r['final_loss']:.4f} (chance {r['chance']:.4f}), task accuracy "
              f"{r['task_accuracy']:.3f} (chance {r['chance_accuracy']:.3f})", flush=True)
        if a.json:
            atomic_write_text(a.json, json.dumps(results, indent=1) + "\n")
    if a.json:
        atomic_write_text(a.json, json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

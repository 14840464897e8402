"""Is it the encoder or the offline RL? CORRO's actor-critic, with the *true* task as its task vector, on a cell's data.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/context_oracle.py RUN_DIR [--arms oracle oracle-cql bc]
        [--updates 5000] [--eval-every 1000] [--json OUT] [KEY=VALUE ...]

``RUN_DIR`` is a trained CORRO (or CSRO) cell; its ``config.yaml`` gives the data (``data_dir``, family,
``train.quality``, ``train.ratio``: override ``data_dir=...`` where the data live elsewhere) and the actor-critic's
settings (``model.corro.*``: hidden sizes, learning rate, γ, τ, α, meta-batch, batch, action units). Each arm
replaces the learned task vector z by the family's own task vector (``TaskFamily.sac_task_vector``: Point-robot's
goal, Cheetah-vel's velocity, ...), so whatever the arm cannot do, no encoder can fix:

- ``oracle``: CORRO's SAC (``lpdt.methods.context.sac.sac_losses``, fixed α, twin Q, no conservatism) on
  ``cat(s, task)``, the same number of tasks and transitions an update;
- ``oracle-cql``: the same with CQL(H) (``--cql-weight``, the option ``model.corro.cql_weight`` that no reference
  config turns on): does a conservative critic learn where plain offline SAC does not?
- ``bc``: behaviour cloning (the actor's log-likelihood of the data's actions, its entropy term at the same α):
  what copying the data's average policy gets;
- ``encoder``: no training — the cell's own trained networks (``RUN_DIR`` must hold its checkpoints), evaluated
  with three contexts (each task's episode returns, sorted, beside their mean): a test task's prompt episode (the
  few-shot protocol the cell reports), one of the test task's own ``train.quality`` episodes (the data the encoder
  was trained on: CORRO's in-distribution test), and a training task's (the first five): where does the learned
  policy fail? Beside it the task vectors themselves:
  for each test task, z of each of its prompt episodes and of 20 of its data episodes; the spread of z within a
  task against the distance between tasks' mean z, and the distance from a task's prompt-mean z to its own
  data-mean z against the distance to the nearest other task's; and the training tasks' mean codes against their
  true task vectors (CORRO: the mean code over every data transition; CSRO: the mean task vector of up to 20 of
  the task's episodes);
- ``zfixed``: a fresh SAC on ``cat(s, z̄_task)``, z̄_task the mean of the cell's frozen encoder's codes over all of
  the task's data transitions — one fixed vector a task, the encoder's information without a context's noise;
  evaluated with z̄ of the test task's data (``return``) and of its prompt set (``return_prompt``);
- ``zfixed-std``: the same with each of z̄'s dimensions standardised over the training tasks (mean 0, std 1; the
  test tasks' z̄ by the same statistics): the information of ``zfixed`` at the oracle's scale;
- ``zfixed-std-cql``: ``zfixed-std`` with CQL(H) (``--cql-weight``): is what keeps it below the oracle the
  critic's overrating (a conservative critic removes it) or the codes' information?
- ``readout``: the oracle's SAC on the goal as the codes can tell it: a least-squares map (with a bias) from z̄ to
  the task vector, fitted on the training tasks; each training task gets its leave-one-task-out prediction (the
  error a test task's prediction has), the test tasks the map fitted on all training tasks. The information the
  codes hold, in the oracle's units and scale: where it matches ``oracle``, the codes know enough;
- ``csro-oracle`` (a CSRO cell only): CSRO's own update (``CSROLearner.make_update`` at the cell's
  ``model.csro.*``: BRAC's dual-KL critic and its penalty α, Q, V and its target, the reward scale, the cell's
  sampler and context size) with the true task vector as every context transition's code, so the task vector is
  the true task exactly (the encoder and CLUB steps still run and change nothing the actor-critic reads). Where it
  reaches what the cell does not, the encoder is what holds CSRO back; where it does not, its offline RL;
- ``zcontext``: CORRO's main stage again, in this loop: the cell's frozen encoder, a fresh attention aggregator
  trained through the critic, one random episode of the task as each update's context; evaluated with one data
  episode (``return``) and one prompt episode (``return_prompt``) of the test task as the context. Where it fails
  and ``zfixed`` does not, the per-episode context is what the critic cannot learn from.

Every ``--eval-every`` updates: the return on the test tasks (``--episodes`` a task, eval seed ``--seed``,
deterministic actions) and, for the SAC arms, the critic's value of the policy's first action against the value
the episode then realised — ``Q(s_0, π(s_0))`` against ``Σ_t γ^t r_t + γ^T min Q(s_T, π(s_T))`` (the 20-step
discounted return closed by the critic's own tail; both without the entropy bonus): a critic that rates its
policy far above what it does is extrapolating. The cell's own return (its ``eval/last.json``) and the random and
expert references are printed beside. The result is a diagnosis at a small budget, not a method.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from lpdt.config import make_config, to_dict
from lpdt.data.storage import load_episodes, load_prompts
from lpdt.envs.rollout import run_batched
from lpdt.methods.context.common import (
    ActionMap,
    ContextPolicy,
    ContextSampler,
    TransitionTable,
    context_of,
    stack_contexts,
)
from lpdt.methods.context.csro import CSRO, CSROLearner
from lpdt.methods.context.sac import TanhGaussianActor, TwinQ, sac_losses, soft_update
from lpdt.runs import load_run, read_run_config
from lpdt.train.loop import load_training_data

ARMS = ("oracle", "oracle-cql", "bc", "encoder", "zfixed", "zfixed-std", "zfixed-std-cql", "readout", "zcontext",
        "csro-oracle")
MEAN_CODE_ARMS = ("zfixed", "zfixed-std", "zfixed-std-cql", "readout")  # one fixed vector a task, from its mean code
CQL_ARMS = ("oracle-cql", "zfixed-std-cql")


class OraclePolicy:
    """Deterministic actions of ``actor`` on ``cat(s, task_vector)``; records what the value check needs."""

    def __init__(
        self,
        actor: TanhGaussianActor,
        critic: TwinQ | None,
        vectors: np.ndarray,
        amap: ActionMap,
        gamma: float,
        q_scale: float = 1.0,
    ) -> None:
        """``q_scale``: the critic's reward scale (CSRO's ``reward_scale``): its values are divided by it, so the
        value check reads in the env's reward units."""
        self.actor, self.critic, self.amap, self.gamma, self.q_scale = actor, critic, amap, gamma, q_scale
        self.vectors = torch.as_tensor(vectors, dtype=torch.float32)  # [N, task]
        self.q0: np.ndarray | None = None
        self.last_obs: np.ndarray | None = None

    def reset(self, n: int) -> None:
        if n != len(self.vectors):
            raise ValueError(f"{n} envs but {len(self.vectors)} task vectors")
        self.q0, self.disc, self.t = None, np.zeros(n), 0

    def _q(self, x: torch.Tensor, a: torch.Tensor) -> np.ndarray:
        q1, q2 = self.critic(x, a)
        return torch.min(q1, q2).squeeze(-1).numpy() / self.q_scale

    @torch.inference_mode()
    def act(self, obs: np.ndarray, t: int) -> np.ndarray:
        x = torch.cat([torch.as_tensor(obs, dtype=torch.float32), self.vectors], -1)
        a = self.actor.act(x)
        if t == 0 and self.critic is not None:
            self.q0 = self._q(x, a)
        self.last_obs, self.t = obs.copy(), t
        return self.amap.to_env(a.numpy())

    def observe(self, rewards: np.ndarray) -> None:
        self.disc += self.gamma**self.t * rewards

    @torch.inference_mode()
    def realised(self, final_obs: np.ndarray, steps: int) -> np.ndarray:
        """``Σ_t γ^t r_t + γ^T min Q(s_T, π(s_T))`` per env."""
        x = torch.cat([torch.as_tensor(final_obs, dtype=torch.float32), self.vectors], -1)
        return self.disc + self.gamma**steps * self._q(x, self.actor.act(x))


def evaluate(fam, tasks: list[int], episodes: int, seed: int, policy: OraclePolicy) -> dict[str, float]:
    """Test-task return; for a critic, also the first state's value against what the episode realised."""
    res = run_batched(fam, tasks, episodes, policy, seed)
    out = {"return": res.score, "per_task": {str(k): v for k, v in res.per_task().items()}}
    if policy.critic is not None and policy.q0 is not None:
        # The rollout hands the policy no observation after the last step: the tail is read at s_{T-1} (the last
        # observation it acted on) in place of s_T, an approximation where the policy has settled.
        tail = policy.realised(policy.last_obs, policy.t + 1)
        out["q_first"] = float(np.mean(policy.q0))
        out["q_realised"] = float(np.mean(tail))
        out["q_gap"] = out["q_first"] - out["q_realised"]
    return out


def encoder_arm(run: Path, cfg, fam, train_tasks: list[int], episodes: int, seed: int) -> dict[str, object]:
    """The cell's trained policy under three contexts, and its task vectors' geometry (the module docstring)."""
    model, _, _ = load_run(run)
    model.eval()
    amap: ActionMap = model.action_map
    test = list(fam.test_tasks)
    some_train = list(train_tasks)[:5]
    data = load_episodes(cfg.data_dir, fam, cfg.train.quality, test + some_train, cfg.train.ratio)
    prompts = load_prompts(cfg.data_dir, fam, test)
    rng = np.random.default_rng([seed, 13])
    out: dict[str, object] = {}
    for name, tasks, source in (
        ("test_prompt", test, prompts),
        ("test_data", test, data),
        ("train_data", some_train, data),
    ):
        contexts = [
            amap.context_to_net(context_of([source[t][int(rng.integers(len(source[t])))]]))
            for t in tasks
            for _ in range(episodes)
        ]
        res = run_batched(
            fam, tasks, episodes, ContextPolicy(model.task_vector, model.actor, contexts, action_map=amap), seed
        )
        data_mean = float(np.mean([np.mean([float(e.rewards.sum()) for e in data[t]]) for t in tasks]))
        out[name] = {
            "return": res.score,
            "per_task": {str(k): v for k, v in res.per_task().items()},
            "episode_returns": {str(t): np.sort(r).round(1).tolist() for t, r in zip(tasks, res.returns, strict=True)},
            "tasks": tasks,
            "data_mean_return": data_mean,
        }
        print(
            f"   encoder  context {name:<11}: return {res.score:.3f} (the tasks' data mean {data_mean:.3f})", flush=True
        )

    @torch.inference_mode()
    def codes(eps) -> np.ndarray:
        b = {
            k: torch.from_numpy(v)
            for k, v in stack_contexts([amap.context_to_net(context_of([e])) for e in eps]).items()
        }
        return model.task_vector(b).numpy()

    zp = {t: codes(prompts[t]) for t in test}
    zd = {
        t: codes([data[t][int(i)] for i in rng.choice(len(data[t]), size=min(20, len(data[t])), replace=False)])
        for t in test
    }
    mp = {t: zp[t].mean(0) for t in test}
    md = {t: zd[t].mean(0) for t in test}
    within = float(np.mean([np.linalg.norm(zd[t] - md[t], axis=1).mean() for t in test]))
    between = float(np.mean([np.linalg.norm(md[a] - md[b]) for a in test for b in test if a < b]))
    own = float(np.mean([np.linalg.norm(mp[t] - md[t]) for t in test]))
    nearest_other = float(np.mean([min(np.linalg.norm(mp[t] - md[u]) for u in test if u != t) for t in test]))
    hits = int(sum(min(test, key=lambda u: np.linalg.norm(mp[t] - md[u])) == t for t in test))
    # The training tasks' mean codes against their true task vectors: how much of the task they hold (a linear
    # read-out, leave-one-task-out R² per task-vector dimension) and at what scale (std over tasks, per dimension).
    train_data = load_episodes(cfg.data_dir, fam, cfg.train.quality, train_tasks, cfg.train.ratio)
    if hasattr(model, "task_mean_codes"):  # CORRO: the mean code over every data transition of the task
        zbar = model.task_mean_codes(TransitionTable(train_data, train_tasks, amap), torch.device("cpu")).numpy()
    else:  # CSRO (no such method): the mean of the task vectors of up to 20 of the task's episodes
        zbar = np.stack([codes(train_data[t][:20]).mean(0) for t in train_tasks])  # [n_train, z]
    goal = np.stack([fam.sac_task_vector(t) for t in train_tasks])  # [n_train, task]
    design = np.c_[zbar, np.ones(len(zbar))]
    pred = np.zeros_like(goal)
    for i in range(len(zbar)):
        keep = np.arange(len(zbar)) != i
        pred[i] = design[i] @ np.linalg.lstsq(design[keep], goal[keep], rcond=None)[0]
    r2 = 1 - ((pred - goal) ** 2).sum(0) / ((goal - goal.mean(0)) ** 2).sum(0)
    out["z_train"] = {
        "loo_linear_r2": [float(v) for v in r2],
        "mean_code_std": [float(v) for v in zbar.std(0)],
        "task_vector_std": [float(v) for v in goal.std(0)],
    }
    print(
        "   encoder  training tasks' mean codes: "
        + ", ".join(f"{k} {np.round(v, 3).tolist()}" for k, v in out["z_train"].items()),
        flush=True,
    )
    out["z"] = {
        "within_task_spread": within,
        "between_task_distance": between,
        "prompt_to_own_data": own,
        "prompt_to_nearest_other": nearest_other,
        "prompt_nearest_is_own": f"{hits}/{len(test)}",
    }
    print(
        "   encoder  z: "
        + ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in out["z"].items()),
        flush=True,
    )
    return out


class OracleCSRO(CSRO):
    """CSRO's networks whose encoder's codes are the true task vector of each context's task (``vectors[task]``,
    ``task`` the batch's indices into the training tasks); ``0 x`` the encoder's parameters keeps its step's graph
    whole, so the update runs unchanged and its encoder step moves nothing (a zero gradient)."""

    def __init__(self, vectors: np.ndarray, *args) -> None:
        super().__init__(*args)
        self.register_buffer("vectors", torch.as_tensor(vectors, dtype=torch.float32))  # [n_train, task]

    def codes(self, batch):
        T, N = batch["ctx_mask"].shape
        anchor = 0.0 * sum(p.sum() for p in self.encoder.parameters())
        return self.vectors[batch["task"]].unsqueeze(1).expand(T, N, -1) + anchor  # [T, N, task]


def csro_oracle_arm(cfg, fam, amap: ActionMap, table: TransitionTable, train_vec: np.ndarray, eval_vec: np.ndarray,
                    tasks, a):
    """CSRO's own update with the true task as its task vector (the module docstring); its curve."""
    c = cfg.model.csro
    low, high = (torch.from_numpy(b.copy()) for b in amap.net_box)
    torch.manual_seed(cfg.train.seed)
    model = OracleCSRO(train_vec, replace(c, z_dim=train_vec.shape[1]), fam.obs_dim, fam.act_dim, low, high)
    learner = CSROLearner()
    update = learner.make_update(cfg, model, learner.make_optimizer(model, cfg), torch.device("cpu"))
    sampler = ContextSampler(table, c.meta_batch, c.batch_size, "uniform", c.context_batch, seed=cfg.train.seed)
    curve, t0 = [], time.perf_counter()
    for step in range(1, a.updates + 1):
        parts, _ = update(sampler.sample_torch())
        if step % a.eval_every == 0 or step == a.updates:
            policy = OraclePolicy(model.actor, model.qf, eval_vec, amap, float(c.gamma), q_scale=float(c.reward_scale))
            ev = evaluate(fam, tasks, a.episodes, a.seed, policy)
            row = {"step": step, **{k: float(v) for k, v in parts.items()}, **ev}
            row["elapsed_s"] = round(time.perf_counter() - t0, 1)
            curve.append(row)
            print(f"csro-oracle {step:>6}: " + ", ".join(
                f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items() if k != "step"),
                flush=True)
    return {"curve": curve, "final": curve[-1] if curve else None}


def readout(codes: np.ndarray, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[str, object]]:
    """Least squares ``[z, 1] @ W ≈ goal`` over the training tasks (``codes`` [n, z], ``goals`` [n, g]): each task's
    leave-one-task-out prediction [n, g], ``W`` fitted on all [z + 1, g], and the fit's R² per goal dimension
    (in-sample and leave-one-out)."""
    x = np.c_[codes, np.ones(len(codes))].astype(np.float64)
    y = goals.astype(np.float64)
    w = np.linalg.lstsq(x, y, rcond=None)[0]
    loo = np.stack(
        [x[i] @ np.linalg.lstsq(np.delete(x, i, 0), np.delete(y, i, 0), rcond=None)[0] for i in range(len(x))]
    )
    ss = ((y - y.mean(0)) ** 2).sum(0)
    r2 = {
        "in_sample": (1 - ((y - x @ w) ** 2).sum(0) / ss).round(3).tolist(),
        "leave_one_out": (1 - ((y - loo) ** 2).sum(0) / ss).round(3).tolist(),
    }
    return loo.astype(np.float32), w, r2


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("run", help="a trained CORRO or CSRO cell (its config.yaml and eval/last.json)")
    ap.add_argument("overrides", nargs="*", help="KEY=VALUE on the cell's config (e.g. data_dir=...)")
    ap.add_argument("--arms", nargs="+", default=list(ARMS), choices=ARMS)
    ap.add_argument("--updates", type=int, default=5000)
    ap.add_argument("--eval-every", type=int, default=1000)
    ap.add_argument("--episodes", type=int, default=5, help="evaluation episodes a test task")
    ap.add_argument("--seed", type=int, default=0, help="evaluation seed (the reported protocol's first)")
    ap.add_argument("--cql-weight", type=float, default=1.0)
    ap.add_argument("--json", type=Path, help="write the results here")
    a = ap.parse_args(argv)

    run = Path(a.run)
    cfg = read_run_config(run)
    if a.overrides:
        cfg = make_config(base=to_dict(cfg), overrides=a.overrides)
    section = cfg.model.variant
    if section not in ("corro", "csro"):
        print(f"error: {run} is a {section!r} run; give a CORRO or CSRO cell", file=sys.stderr)
        return 2
    c = getattr(cfg.model, section)
    data = load_training_data(cfg)
    fam = data.family
    amap = ActionMap(*fam.action_bounds(), units=c.actions)
    table = TransitionTable(data.episodes, data.tasks, amap)
    vec = {t: fam.sac_task_vector(t) for t in fam.all_tasks}
    train_vec = np.stack([vec[t] for t in data.tasks]).astype(np.float32)  # [n_train, task]
    tasks = list(fam.test_tasks)
    eval_vec = np.repeat(np.stack([vec[t] for t in tasks]), a.episodes, axis=0)
    low, high = (torch.from_numpy(b.copy()) for b in amap.net_box)
    meta_batch, batch = min(int(c.meta_batch), len(data.tasks)), int(c.batch_size)
    gamma, tau, alpha = float(c.gamma), float(getattr(c, "tau", 0.005)), float(getattr(c, "alpha", 0.2))
    cell = json.loads((run / "eval" / "last.json").read_text()) if (run / "eval" / "last.json").is_file() else {}
    refs = cell.get("references", {})
    ref = {k: float(np.mean([v[str(t)] for t in tasks])) for k, v in refs.items() if all(str(t) in v for t in tasks)}
    print(
        f"{run.name}: {fam.name}, {len(data.tasks)} training tasks, "
        f"{sum(table.size(i) for i in range(len(data.tasks)))}"
        f" transitions ({cfg.train.quality}, ratio {cfg.train.ratio}); cell return {cell.get('mean')}; references "
        f"{ref}; meta-batch {meta_batch} x {batch}, hidden {list(c.hidden)}, lr {c.lr}, gamma {gamma}",
        flush=True,
    )
    results: dict[str, object] = {
        "run": str(run),
        "family": fam.name,
        "cell_return": cell.get("mean"),
        "references": ref,
        "updates": a.updates,
        "episodes": a.episodes,
        "seed": a.seed,
        "settings": {
            "meta_batch": meta_batch,
            "batch_size": batch,
            "hidden": list(c.hidden),
            "lr": c.lr,
            "gamma": gamma,
            "tau": tau,
            "alpha": alpha,
            "cql_weight": a.cql_weight,
            "actions": c.actions,
        },
        "torch_threads": torch.get_num_threads(),
        "arms": {},
    }
    eval_data = (
        load_episodes(cfg.data_dir, fam, cfg.train.quality, tasks, cfg.train.ratio)
        if any(arm in (*MEAN_CODE_ARMS, "zcontext") for arm in a.arms)
        else {}
    )
    eval_prompts = load_prompts(cfg.data_dir, fam, tasks) if eval_data else {}
    for arm in a.arms:
        if arm == "encoder":
            results["arms"][arm] = encoder_arm(run, cfg, fam, data.tasks, a.episodes, a.seed)
            write(results, a.json)
            continue
        if arm == "csro-oracle":
            if section != "csro":
                print(f"error: the csro-oracle arm needs a CSRO cell; {run} is {section!r}", file=sys.stderr)
                return 2
            results["arms"][arm] = csro_oracle_arm(cfg, fam, amap, table, train_vec, eval_vec, tasks, a)
            write(results, a.json)
            continue
        extra: list[torch.nn.Parameter] = []
        vectors, in_dim = train_vec, fam.obs_dim + train_vec.shape[1]
        eval_sets = {"return": eval_vec}
        if arm in (*MEAN_CODE_ARMS, "zcontext"):
            cell_model, _, _ = load_run(run)
            enc = cell_model.encoder.requires_grad_(False)
            in_dim = fam.obs_dim + (train_vec.shape[1] if arm == "readout" else int(c.z_dim))

            def code(ctx: dict[str, np.ndarray], enc=enc) -> torch.Tensor:  # [N, z] codes (net-unit actions)
                return enc(
                    *(
                        torch.from_numpy(np.asarray(ctx[k], np.float32))
                        for k in ("ctx_obs", "ctx_act", "ctx_rew", "ctx_next_obs")
                    )
                )

            def ep_ctx(e) -> dict[str, np.ndarray]:
                return amap.context_to_net(context_of([e]))

            with torch.no_grad():
                if arm in MEAN_CODE_ARMS:
                    vectors = cell_model.task_mean_codes(table, torch.device("cpu")).numpy()  # [n_train, z]
                    eval_sets = {
                        name: np.repeat(
                            np.stack([code(amap.context_to_net(context_of(src[t]))).mean(0).numpy() for t in tasks]),
                            a.episodes,
                            axis=0,
                        )
                        for name, src in (("return", eval_data), ("return_prompt", eval_prompts))
                    }
                    if arm in ("zfixed-std", "zfixed-std-cql"):
                        mu, sd = vectors.mean(0), vectors.std(0) + 1e-8
                        vectors = (vectors - mu) / sd
                        eval_sets = {k: (v - mu) / sd for k, v in eval_sets.items()}
                    elif arm == "readout":
                        vectors, w, fit = readout(vectors, train_vec)
                        eval_sets = {k: np.c_[v, np.ones(len(v))] @ w for k, v in eval_sets.items()}
                        results["readout"] = fit
            if arm == "zcontext":
                from lpdt.methods.context.corro_model import AttentionAggregator

                agg = AttentionAggregator(int(c.z_dim))
                extra = list(agg.parameters())
        torch.manual_seed(cfg.train.seed)
        rng = np.random.default_rng([cfg.train.seed, 11])
        actor = TanhGaussianActor(in_dim, fam.act_dim, c.hidden, low, high)
        critic = TwinQ(in_dim, fam.act_dim, c.hidden) if arm != "bc" else None
        target = TwinQ(in_dim, fam.act_dim, c.hidden) if critic is not None else None
        if target is not None:
            target.load_state_dict(critic.state_dict())
            target.requires_grad_(False)
        params = list(actor.parameters()) + (list(critic.parameters()) if critic is not None else []) + extra
        opt = torch.optim.Adam(params, lr=float(c.lr))
        curve, t0 = [], time.perf_counter()
        for step in range(1, a.updates + 1):
            idx = rng.choice(len(data.tasks), size=meta_batch, replace=False)
            draws = [table.draw(int(i), batch, rng) for i in idx]
            b = {k: torch.from_numpy(np.concatenate([d[k] for d in draws])) for k in draws[0]}
            if arm == "zcontext":  # one random episode of each task, encoded (frozen) and pooled (trained)
                ctx = stack_contexts([table.episode(int(i), rng) for i in idx])
                with torch.no_grad():
                    z = code(
                        {
                            k: ctx[k].reshape(-1, *ctx[k].shape[2:])
                            for k in ("ctx_obs", "ctx_act", "ctx_rew", "ctx_next_obs")
                        }
                    )
                z = agg(z.reshape(len(idx), -1, z.shape[-1]), torch.from_numpy(ctx["ctx_mask"]))  # [T, z]
                tv = z.repeat_interleave(batch, dim=0)  # [T*B, z]
            else:
                tv = torch.from_numpy(np.repeat(vectors[idx], batch, axis=0).astype(np.float32))  # [T*B, task]
            x, x2 = torch.cat([b["obs"], tv], -1), torch.cat([b["next_obs"], tv], -1)
            if critic is None:  # behaviour cloning: max log π(a_data | x), the entropy term at α
                mean, log_std = actor.params(x)
                u = torch.atanh(((b["act"] - actor.center) / actor.scale).clamp(-1 + 1e-5, 1 - 1e-5))
                log_normal = (-0.5 * ((u - mean) / log_std.exp()).pow(2) - log_std).sum(-1)
                _, log_p = actor.sample(mean, log_std)
                loss = -log_normal.mean() + alpha * log_p.mean()
                parts = {"bc_loss": float(loss.detach())}
            else:
                out = sac_losses(
                    actor,
                    critic,
                    target,
                    x,
                    b["act"],
                    b["rew"],
                    x2,
                    b["done"],
                    gamma=gamma,
                    alpha=alpha,
                    cql_weight=a.cql_weight if arm in CQL_ARMS else 0.0,
                )
                loss = out["q_loss"] + out["actor_loss"]
                parts = {"q_loss": float(out["q_loss"].detach()), "q_mean": float(out["q_mean"])}
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if target is not None:
                soft_update(target, critic, tau)
            if step % a.eval_every == 0 or step == a.updates:
                if arm == "zcontext":
                    erng = np.random.default_rng([a.seed, 17])
                    with torch.no_grad():
                        eval_sets = {}
                        for name, src in (("return", eval_data), ("return_prompt", eval_prompts)):
                            ctx = stack_contexts(
                                [
                                    ep_ctx(src[t][int(erng.integers(len(src[t])))])
                                    for t in tasks
                                    for _ in range(a.episodes)
                                ]
                            )
                            zc = code(
                                {
                                    k: ctx[k].reshape(-1, *ctx[k].shape[2:])
                                    for k in ("ctx_obs", "ctx_act", "ctx_rew", "ctx_next_obs")
                                }
                            )
                            eval_sets[name] = agg(
                                zc.reshape(len(ctx["ctx_mask"]), -1, zc.shape[-1]), torch.from_numpy(ctx["ctx_mask"])
                            ).numpy()
                row = {"step": step, **parts}
                for name, vecs in eval_sets.items():
                    ev = evaluate(fam, tasks, a.episodes, a.seed, OraclePolicy(actor, critic, vecs, amap, gamma))
                    if name == "return":
                        row.update({k: v for k, v in ev.items() if k != "per_task"})
                    else:
                        row[name] = ev["return"]
                row["elapsed_s"] = round(time.perf_counter() - t0, 1)
                curve.append(row)
                print(
                    f"{arm:>10} {step:>6}: "
                    + ", ".join(
                        f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items() if k != "step"
                    ),
                    flush=True,
                )
        results["arms"][arm] = {"curve": curve, "final": curve[-1] if curve else None}
        write(results, a.json)
    write(results, a.json)
    return 0


def write(results: dict[str, object], path: Path | None) -> None:
    """The results so far (after every arm), atomically."""
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(results, indent=1) + "\n")
    tmp.replace(path)


if __name__ == "__main__":
    sys.exit(main())

"""Evaluation speed, side by side in one run: batched-fast vs batched-plain vs one env at a time.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/eval_speed.py [--families point_robot,cheetah_vel]
        [--episodes 20] [--repeats 3] [--device cpu] [--json out.json]

Per family: a Prompt-DT (scratch GPT-2, 3 layers, 1 head, 128 wide; K* = 5, K = 20; random
weights — the env steps and the number of steps do not depend on them) on the 5 test tasks ×
``--episodes`` episodes, all three ways on the same envs and seeds:

- ``fast``: ``eval.fast=true`` — the batched rollout with the cached prompt and KV-cached decoding;
- ``plain``: ``eval.fast=false`` — one batched forward of the whole prompt + padded window per step;
- ``one-at-a-time``: the plain policy with one batch-1 forward per env per step (the naive way).

The three must act the same (checked). Also reported, for the fast path: the model's share of each
step — time inside the backbone calls against the whole ``act`` (embeddings, heads, host ↔ device
copies, cache bookkeeping) — and the bare backbone forward of the plain path's full token tensor
``[N, 3(K*+K), E]`` on the same batch, so per-step cost reads against the bare model forward.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from tests.conftest import make_episodes  # noqa: E402

from lpdt.config import EvalConfig, make_config  # noqa: E402
from lpdt.data.arrays import StateNorm  # noqa: E402
from lpdt.envs import get_family  # noqa: E402
from lpdt.envs.rollout import run_batched
from lpdt.eval.evaluate import make_policy  # noqa: E402
from lpdt.methods.dt.policy import DTPolicy, prompt_window  # noqa: E402
from lpdt.methods.dt.prompt_dt import PromptDT  # noqa: E402


class OneAtATime(DTPolicy):
    """The plain policy, one batch-1 model forward per env per step (same actions)."""

    @torch.inference_mode()
    def act(self, obs: np.ndarray, t: int) -> np.ndarray:
        self.record(obs, t)
        batch = self.context(t)
        out = [self.model({k: v[i:i + 1] for k, v in batch.items()}, with_reg=False)["action"][:, -1]
               for i in range(obs.shape[0])]
        action = torch.cat(out).float().cpu().numpy()  # [N, act]
        self.actions[:, t] = action
        return action


class Timed:
    """Wraps a policy: wall time inside ``act`` and inside the backbone's calls."""

    def __init__(self, pol: DTPolicy, device: torch.device) -> None:
        self.pol, self.device = pol, device
        self.act_s = self.model_s = 0.0
        self.steps = 0
        self.obs: list[np.ndarray] = []
        self.rewards: list[np.ndarray] = []
        bb = pol.model.backbone
        for name in ("forward", "forward_cached"):
            inner = getattr(bb, name)

            def timed(*a: object, _inner=inner, **k: object) -> torch.Tensor:
                self._sync()
                tic = time.perf_counter()
                out = _inner(*a, **k)
                self._sync()
                self.model_s += time.perf_counter() - tic
                return out

            setattr(bb, name, timed)  # instance attribute: shadows the method on this model only
        self._bb = bb

    def _sync(self) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize()

    def restore(self) -> None:
        for name in ("forward", "forward_cached"):
            self._bb.__dict__.pop(name, None)

    def reset(self, n: int) -> None:
        tic = time.perf_counter()
        self.pol.reset(n)  # the fast policy runs the prompt here, once
        self.reset_s = time.perf_counter() - tic
        self.model_s = 0.0  # per-step model time counts inside act only

    def act(self, obs: np.ndarray, t: int) -> np.ndarray:
        self.obs.append(obs.copy())
        tic = time.perf_counter()
        out = self.pol.act(obs, t)
        self.act_s += time.perf_counter() - tic
        self.steps += 1
        return out

    def observe(self, rewards: np.ndarray) -> None:
        self.rewards.append(rewards.copy())
        self.pol.observe(rewards)


def replay(pol: DTPolicy, obs: list[np.ndarray], rewards: list[np.ndarray], steps: int) -> np.ndarray:
    """Feed a recorded rollout's observations and rewards to ``pol`` (open loop): its actions ``[N, steps, act]``.

    Closed-loop rollouts of a chaotic env (HalfCheetah) amplify float-level differences into different
    trajectories, so "same actions" is checked on the same inputs.
    """
    pol.reset(obs[0].shape[0])
    for t in range(steps):
        pol.act(obs[t], t)
        pol.observe(rewards[t])
    return pol.actions[:, :steps]


def bare_forward_s(model: PromptDT, n: int, tokens: int, device: torch.device, reps: int) -> float:
    """Seconds of one bare backbone forward on ``[n, tokens, E]`` (no embeddings, no heads), best of ``reps``."""
    x = torch.randn(n, tokens, model.embed_dim, device=device)
    mask = torch.ones(n, tokens, dtype=torch.long, device=device)
    best = float("inf")
    with torch.inference_mode():
        model.backbone(x, mask)
        for _ in range(reps):
            if device.type == "cuda":
                torch.cuda.synchronize()
            tic = time.perf_counter()
            model.backbone(x, mask)
            if device.type == "cuda":
                torch.cuda.synchronize()
            best = min(best, time.perf_counter() - tic)
    return best


def sliding_step_costs(make, model: PromptDT, n: int, obs_dim: int, K: int, Kp: int, device: torch.device,
                       reps: int = 15) -> dict[str, float]:
    """Seconds of one sliding-window step (t ≥ K), alternated and best of ``reps`` (robust to machine load):
    the fast and the plain policy's ``act``, the fast path's own backbone call alone (the cached prompt +
    3K − 1 window tokens) and the bare backbone forward of the plain path's full ``[n, 3(K*+K), E]``."""
    rng = np.random.default_rng(0)
    pols = {"fast": make("fast"), "plain": make("plain")}
    for pol in pols.values():
        pol.reset(n)
        pol.states[:] = rng.normal(size=pol.states.shape)
        pol.actions[:] = rng.uniform(-1, 1, size=pol.actions.shape)
    t = K + 3
    obs = rng.normal(size=(n, obs_dim)).astype(np.float32)
    kv = pols["fast"].kv
    tok = torch.randn(n, 3 * K - 1, model.embed_dim, device=device)
    full = torch.randn(n, 3 * (Kp + K), model.embed_dim, device=device)
    ones = torch.ones(n, 3 * (Kp + K), dtype=torch.long, device=device)

    def fast_act() -> None:
        kv.reset_window()  # as when t advances: the window slid, so it is recomputed
        pols["fast"].act(obs, t)

    def fast_model() -> None:
        kv.reset_window()
        kv.extend(tok, 0, 0)

    fns = {"fast_act": fast_act, "plain_act": lambda: pols["plain"].act(obs, t),
           "fast_backbone_call": fast_model, "bare_full_forward": lambda: model.backbone(full, ones)}
    best = dict.fromkeys(fns, float("inf"))
    with torch.inference_mode():
        for _ in range(reps + 1):
            for k, fn in fns.items():
                if device.type == "cuda":
                    torch.cuda.synchronize()
                tic = time.perf_counter()
                fn()
                if device.type == "cuda":
                    torch.cuda.synchronize()
                best[k] = min(best[k], time.perf_counter() - tic)
    return best


def bench_family(name: str, episodes: int, repeats: int, device: torch.device, one_at_a_time: bool) -> dict:
    fam = get_family(name)
    cfg = make_config(overrides=["model.embed_dropout=0.0"])
    torch.manual_seed(0)
    low, high = fam.action_bounds()
    model = PromptDT(cfg.model, fam.obs_dim, fam.act_dim, fam.max_episode_steps, 45,
                     action_high=torch.tensor(high), action_low=torch.tensor(low)).to(device).eval()
    eps = make_episodes(fam.test_tasks, n_eps=1, T=fam.max_episode_steps, obs_dim=fam.obs_dim, act_dim=fam.act_dim)
    rng = np.random.default_rng(0)
    windows = {t: prompt_window(eps[t][0], cfg.model.prompt_len, rng) for t in fam.test_tasks}
    prompts = [windows[t] for t in fam.test_tasks for _ in range(episodes)]
    for p in prompts:
        p["states"][:, 0] = 0.0  # make_episodes encodes ids in obs 0; keep the inputs O(1)
    norm = StateNorm(np.zeros(fam.obs_dim, np.float32), np.ones(fam.obs_dim, np.float32))
    n = len(prompts)
    K, Kp, T = cfg.model.context_len, cfg.model.prompt_len, fam.max_episode_steps
    rtg_scale = fam.rtg_scale

    def make(kind: str) -> DTPolicy:
        if kind == "one-at-a-time":
            return OneAtATime(model, prompts, norm, rtg_scale, fam.eval_target, K, T, fam.act_dim, device)
        ecfg = EvalConfig(fast=kind == "fast")
        return make_policy(model, cfg.model, ecfg, prompts, norm, rtg_scale, fam.eval_target, T, fam.act_dim, device)

    kinds = ["fast", "plain"] + (["one-at-a-time"] if one_at_a_time else [])
    res: dict[str, dict] = {}
    for rep in range(repeats):
        for kind in kinds:  # interleaved, so that load on the machine hits every kind alike
            if kind == "one-at-a-time" and rep > 0:
                continue  # slow: once is enough
            timed = Timed(make(kind), device)
            tic = time.perf_counter()
            run_batched(fam, fam.test_tasks, episodes, timed, seed=0)
            wall = time.perf_counter() - tic
            timed.restore()
            rec = {"_timed": timed, "wall_s": wall, "reset_s": timed.reset_s,
                   "act_s_per_step": timed.act_s / timed.steps, "model_s_per_step": timed.model_s / timed.steps,
                   "steps": timed.steps}
            if kind not in res or wall < res[kind]["wall_s"]:
                res[kind] = rec
    ref = res["fast"].pop("_timed")
    for kind in kinds[1:]:
        res[kind].pop("_timed")
        steps = T if kind == "plain" else min(T, K + 5)  # batch-1 replay: the first K + 5 steps (both phases)
        a = replay(make(kind), ref.obs, ref.rewards, steps)
        err = float(np.abs(a - ref.pol.actions[:, :steps]).max())
        assert err < 1e-4, f"{kind} acted differently from fast on the same inputs (max |Δa| {err:.2e})"
        res[kind]["max_abs_action_diff_vs_fast"] = err
        res[kind]["action_check_steps"] = steps
    bare = bare_forward_s(model, n, 3 * (Kp + K), device, reps=10)
    fast = res["fast"]
    # Point-robot's 20-step episodes never slide a K = 20 window: no sliding step to time
    slide = sliding_step_costs(make, model, n, fam.obs_dim, K, Kp, device) if T > K + 3 else None
    out = {
        "family": name, "envs": n, "steps": T, "device": str(device), "threads": torch.get_num_threads(),
        "results": res,
        "bare_full_forward_s": bare,
        "fast_act_over_its_model_calls": fast["act_s_per_step"] / fast["model_s_per_step"],
        "fast_act_over_bare_full_forward": fast["act_s_per_step"] / bare,
        "plain_act_over_bare_full_forward": res["plain"]["act_s_per_step"] / bare,
        "speedup_fast_vs_plain": res["plain"]["wall_s"] / fast["wall_s"],
        "sliding_step_s": slide,
    }
    if slide is not None:
        out.update(sliding_fast_act_over_its_backbone_call=slide["fast_act"] / slide["fast_backbone_call"],
                   sliding_fast_act_over_bare_full_forward=slide["fast_act"] / slide["bare_full_forward"],
                   sliding_plain_act_over_fast_act=slide["plain_act"] / slide["fast_act"])
    if one_at_a_time:
        out["speedup_fast_vs_one_at_a_time"] = res["one-at-a-time"]["wall_s"] / fast["wall_s"]
        out["speedup_plain_vs_one_at_a_time"] = res["one-at-a-time"]["wall_s"] / res["plain"]["wall_s"]
    return out


def table(rows: list[dict]) -> str:
    lines = ["| family, envs × steps | fast | plain | one at a time | fast vs one-at-a-time | fast vs plain | "
             "fast act / its backbone calls | fast act / bare full forward | plain act / bare full forward |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        res = r["results"]
        one = res.get("one-at-a-time")
        one_s = f"{one['wall_s']:.2f} s" if one else "—"
        one_x = f"{r['speedup_fast_vs_one_at_a_time']:.1f}×" if one else "—"
        lines.append(
            f"| {r['family']}, {r['envs']} × {r['steps']} | {res['fast']['wall_s']:.2f} s "
            f"| {res['plain']['wall_s']:.2f} s | {one_s} | {one_x} | {r['speedup_fast_vs_plain']:.1f}× "
            f"| {r['fast_act_over_its_model_calls']:.2f} | {r['fast_act_over_bare_full_forward']:.2f} "
            f"| {r['plain_act_over_bare_full_forward']:.2f} |")
    lines.append("")
    lines.append("| family, envs | sliding step (t ≥ K), best of 15 alternated: fast act | plain act | fast's backbone "
                 "call | bare full forward | plain / fast | fast act / its backbone call | fast act / bare full |")
    lines.append("|---|---|---|---|---|---|---|---|")
    for r in (r for r in rows if r["sliding_step_s"] is not None):
        s = r["sliding_step_s"]
        lines.append(f"| {r['family']}, {r['envs']} | {1e3 * s['fast_act']:.1f} ms | {1e3 * s['plain_act']:.1f} ms "
                     f"| {1e3 * s['fast_backbone_call']:.1f} ms | {1e3 * s['bare_full_forward']:.1f} ms "
                     f"| {r['sliding_plain_act_over_fast_act']:.2f}× "
                     f"| {r['sliding_fast_act_over_its_backbone_call']:.2f} "
                     f"| {r['sliding_fast_act_over_bare_full_forward']:.2f} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--families", default="point_robot,cheetah_vel", help="comma-separated task families")
    ap.add_argument("--episodes", type=int, default=20, help="episodes per test task (5 test tasks)")
    ap.add_argument("--repeats", type=int, default=3, help="rollouts of fast and plain (best kept)")
    ap.add_argument("--device", default="cpu", help="cpu or cuda")
    ap.add_argument("--no-one-at-a-time", action="store_true", help="skip the slow batch-1 baseline")
    ap.add_argument("--json", default="", help="also write the results here")
    a = ap.parse_args()
    device = torch.device(a.device)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, device {device}")
    rows = [bench_family(f, a.episodes, a.repeats, device, not a.no_one_at_a_time) for f in a.families.split(",") if f]
    print(table(rows))
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()

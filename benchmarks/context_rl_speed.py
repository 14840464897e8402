"""Throughput of CORRO's and CSRO's training stages on real data: what sizes a CPU cell's step budget.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/context_rl_speed.py -c configs/cpu/cheetah_dir_corro.yaml \
        --updates 50 [KEY=VALUE ...]

Times ``--updates`` main-stage updates (after 3 warm-up updates) and, for CORRO, as many contrastive and CVAE
steps, on the preset's data; prints steps/s of each and the seconds a cell's budget (the preset's
``train.steps`` and stage steps) would take at that rate. One process, the torch threads it is given.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from lpdt.config import make_config
from lpdt.learners import get_learner
from lpdt.train import loop


def rate(fn, n: int) -> float:
    for _ in range(3):
        fn()
    tic = time.perf_counter()
    for _ in range(n):
        fn()
    return n / (time.perf_counter() - tic)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("-c", "--config", required=True)
    ap.add_argument("--updates", type=int, default=50)
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args()
    cfg = make_config(args.config, args.overrides)
    learner = get_learner(cfg)
    sampler, info = loop.make_sampler(cfg)
    model = learner.build_model(cfg, info)
    dev = torch.device("cpu")
    opt = learner.make_optimizer(model, cfg)
    update = learner.make_update(cfg, model, opt, dev)
    out: dict[str, float | int | str] = {"config": args.config, "threads": torch.get_num_threads(),
                                         "train_steps": cfg.train.steps}
    out["update_per_s"] = rate(lambda: update(sampler.sample_torch(dev)), args.updates)
    total = cfg.train.steps / out["update_per_s"]
    if cfg.model.variant == "corro":
        from lpdt.methods.context.corro import contrastive_step

        c = cfg.model.corro
        rng = np.random.default_rng(0)
        eopt = torch.optim.Adam(model.encoder.parameters(), lr=c.encoder_lr)

        def enc() -> None:
            loss = contrastive_step(model, sampler.table, c, rng, dev)
            eopt.zero_grad()
            loss.backward()
            eopt.step()

        out["encoder_step_per_s"] = rate(enc, args.updates)
        total += c.encoder_steps / out["encoder_step_per_s"]
        if model.cvae is not None:
            copt = torch.optim.Adam(model.cvae.parameters(), lr=c.cvae_lr)

            def cv() -> None:
                b = {k: torch.from_numpy(v) for k, v in sampler.table.pooled(c.cvae_batch_size, rng).items()}
                loss, _ = model.cvae.loss(b["obs"], b["act"], b["rew"], b["next_obs"], c.cvae_beta)
                copt.zero_grad()
                loss.backward()
                copt.step()

            out["cvae_step_per_s"] = rate(cv, args.updates)
            total += c.cvae_steps / out["cvae_step_per_s"]
    out["cell_train_s_estimate"] = total
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

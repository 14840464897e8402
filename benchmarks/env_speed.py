"""Env steps per second of each task family (random actions, one process).

    .venv/bin/python benchmarks/env_speed.py            # every family, 2000 steps each
    .venv/bin/python benchmarks/env_speed.py --steps 500 --families cheetah_vel reach

Prints a markdown table. Construction time (family + env, e.g. building the
ML1 benchmark) is reported apart from the stepping rate; resets at episode
ends are included in the rate, as in data collection.
"""

from __future__ import annotations

import argparse
import time

from lpdt.envs import get_family

DEFAULT_FAMILIES = ["point_robot", "cheetah_vel", "cheetah_dir", "ant_dir", "reach", "ml1/pick-place-v3"]


def measure(name: str, steps: int, seed: int = 0) -> dict[str, float | str]:
    """Time ``steps`` random-action steps of the family's first test task."""
    tic = time.perf_counter()
    fam = get_family(name)
    env = fam.make_env(fam.test_tasks[0])
    built = time.perf_counter() - tic
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(steps)]
    env.reset(seed=seed)
    episodes = 0
    tic = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
            episodes += 1
    elapsed = time.perf_counter() - tic
    env.close()
    return {
        "family": name,
        "dims": f"{fam.obs_dim} / {fam.act_dim}",
        "steps_per_s": steps / elapsed,
        "us_per_step": 1e6 * elapsed / steps,
        "build_s": built,
        "episodes": episodes,
    }


def markdown(rows: list[dict[str, float | str]], steps: int) -> str:
    """The results as a markdown table."""
    lines = [
        f"| family | obs / act | steps/s | µs/step | build (s) | episodes in {steps} steps |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['family']} | {r['dims']} | {r['steps_per_s']:,.0f} | {r['us_per_step']:.0f} "
            f"| {r['build_s']:.2f} | {r['episodes']} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--families", nargs="+", default=DEFAULT_FAMILIES)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    rows = []
    for name in args.families:
        try:
            rows.append(measure(name, args.steps, args.seed))
        except ImportError as e:  # optional extra missing: report and go on
            print(f"skipping {name}: {e}")
    print(markdown(rows, args.steps))


if __name__ == "__main__":
    main()

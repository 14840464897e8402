"""scripts/: the export of a study's small result files."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_export_copies_the_small_files_of_evaluated_runs_only(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    done, busy = runs / "a_s0", runs / "b_s0"
    for run in (done, busy):
        (run / "checkpoints" / "step_00000002").mkdir(parents=True)
        (run / "checkpoints" / "step_00000002" / "model.safetensors").write_bytes(b"weights")
        for f in ("config.yaml", "run.json", "params.json", "metrics.jsonl"):
            (run / f).write_text(f"{run.name} {f}")
    (done / "eval").mkdir()
    (done / "eval" / "last.json").write_text("{}")
    (done / "eval" / "last_target1500.json").write_text("{}")
    out = subprocess.run(["bash", str(ROOT / "scripts" / "export_results.sh"), str(runs), str(tmp_path / "res")],
                         capture_output=True, text=True, check=True).stdout
    assert "1 evaluated run(s)" in out and "1 not evaluated" in out
    got = sorted(str(p.relative_to(tmp_path / "res")) for p in (tmp_path / "res").rglob("*") if p.is_file())
    assert got == ["a_s0/config.yaml", "a_s0/eval/last.json", "a_s0/eval/last_target1500.json",
                   "a_s0/metrics.jsonl", "a_s0/params.json", "a_s0/run.json"]
    assert (tmp_path / "res" / "a_s0" / "config.yaml").read_text() == "a_s0 config.yaml"
    bad = subprocess.run(["bash", str(ROOT / "scripts" / "export_results.sh"), str(tmp_path / "nope"), "x"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "no runs folder" in bad.stderr


def test_export_skips_a_run_training_on_to_a_longer_budget(tmp_path: Path) -> None:
    """A sweep that continues a cell to a longer train.steps rewrites its config.yaml before its new evaluation: the
    old eval/last.json beside the new budget is not a result (the commit would pair 2,000 updates' return with a
    4,000-update config and a half-written curve)."""
    runs = tmp_path / "runs"
    cfg = "model:\n  variant: csro\n  steps: 9\ntrain:\n  quality: replay\n  steps: {}\neval:\n  steps: 1\n"
    for name, budget, step in (("on_s0", 4000, 2000), ("done_s0", 4000, 4000), ("old_s0", 2000, None)):
        (runs / name / "eval").mkdir(parents=True)
        (runs / name / "config.yaml").write_text(cfg.format(budget))
        (runs / name / "eval" / "last.json").write_text("{}" if step is None else f'{{"step": {step}, "mean": 1}}')
    out = subprocess.run(["bash", str(ROOT / "scripts" / "export_results.sh"), str(runs), str(tmp_path / "res")],
                         capture_output=True, text=True, check=True).stdout
    assert "2 evaluated run(s)" in out and "1 training on to a longer budget" in out
    assert sorted(p.name for p in (tmp_path / "res").iterdir()) == ["done_s0", "old_s0"]


def test_gpu_scripts_parse_and_the_gpu_study_runs_the_cpu_studys_cells(tmp_path: Path) -> None:
    """gpu_check.sh / gpu_study.sh are valid bash; gpu_study.py's two cells are the CPU study's (r2, Cheetah-dir,
    ratio 1.0, seed 0) but for what a GPU changes: device, bf16, all 30 SmolLM2 layers, the step budget."""
    import importlib.util
    import subprocess

    from lpdt.sweep import load_sweep, select_cells

    root = Path(__file__).resolve().parents[1]
    for script in ("gpu_check.sh", "gpu_study.sh"):
        assert subprocess.run(["bash", "-n", str(root / "benchmarks" / script)]).returncode == 0
    spec = importlib.util.spec_from_file_location("gpu_study", root / "benchmarks" / "gpu_study.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    cfgs = mod.cell_configs(str(tmp_path / "data"), tmp_path / "runs", "/x/body.gguf", "cuda", smoke=False)
    assert set(cfgs) == {"prompt-dt", "lpdt-classifier"}
    study = {c.config.method: c.config for c in select_cells(load_sweep(
        root / "configs" / "sweeps" / "cheetah_cpu_r2.yaml",
        ["sweep.only=family=cheetah_dir,train.ratio=1.0,train.seed=0,method=prompt-dt|lpdt-classifier"]))}
    for name, cfg in cfgs.items():
        ref = study[name]
        assert (cfg.device, cfg.train.amp, cfg.train.steps) == ("cuda", "bf16", mod.PROBE_STEPS)
        keys = ("lr", "batch_per_task", "warmup_steps", "ratio", "quality", "seed")
        assert [getattr(cfg.train, k) for k in keys] == [getattr(ref.train, k) for k in keys]
        assert cfg.family == ref.family == "cheetah_dir"
        assert cfg.model.reg == ref.model.reg and cfg.model.prompt_rtg == ref.model.prompt_rtg
    lpdt = cfgs["lpdt-classifier"].model.backbone
    assert lpdt.n_layers_keep is None and lpdt.lm == "/x/body.gguf" and lpdt.finetune == "lora"
    assert study["lpdt-classifier"].model.backbone.n_layers_keep == 2  # what the CPU study keeps


def test_depth_report_reads_the_probe_cells_and_prompt_dts_band(tmp_path: Path) -> None:
    """benchmarks/depth_report.py on the committed cells: the 2-layer points are round two's LPDT-Classifier
    cells (3 seeds per ratio, their committed returns), Prompt-DT is there as the band, unrun cells are listed."""
    import importlib.util
    import json

    spec = importlib.util.spec_from_file_location("depth_report", ROOT / "benchmarks" / "depth_report.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    rep = mod.collect(str(ROOT / "results"))
    by = {(p["method"], p["ratio"]): p for p in rep["points"]}
    for ratio in (1.0, 0.1):
        two = by[("lpdt-classifier", ratio)]
        assert two["layers"] == 2 and two["seeds"] == [0, 1, 2] and by[("prompt-dt", ratio)]["layers"] is None
        runs = sorted((ROOT / "results" / "cheetah-cpu-r2").glob(f"lpdt-classifier_cheetah_dir_expert-r{ratio}_*"))
        want = [json.loads((r / "eval" / "last.json").read_text())["mean"] for r in runs]
        assert two["return"] == pytest.approx(sum(want) / len(want), abs=1e-6)
        assert two["ci"][0] <= two["return"] <= two["ci"][1] and "return_1500" in two and "action_mse" in two
    assert all("cheetah-cpu-r2" in m for m in rep["missing"])
    assert "| 0.1 | lpdt-classifier | 2 | 3 (0, 1, 2) |" in mod.markdown(rep)
    written = mod.plots(rep, tmp_path)
    assert [p.name for p in written] == ["return_vs_depth.png", "loss_and_step_time_vs_depth.png"]
    assert all(p.stat().st_size > 5000 for p in written)


def test_depth_report_writes_a_one_seed_point_without_a_spread() -> None:
    """A point with one training seed has no std and no CI to report: the table writes its value bare, never
    "± 0.0 [x, x]", and a point with three seeds keeps its mean ± std [CI]."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("depth_report", ROOT / "benchmarks" / "depth_report.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)

    def point(seeds: list[int], ret: float, std: float) -> dict:
        return {"method": "lpdt-classifier-l8", "ratio": 1.0, "layers": 8, "seeds": seeds, "return": ret, "std": std,
                "ci": [ret - std, ret + std], "return_1500": ret - 100, "std_1500": std, "seeds_1500": len(seeds),
                "action_mse": 0.12, "action_mse_std": std / 1000, "s_per_step": 2.71}

    table = mod.markdown({"points": [point([0], 840.6, 0.0), point([0, 1, 2], 621.9, 136.3)], "missing": []})
    one, three = table.splitlines()[2], table.splitlines()[3]
    assert "| 840.6 (one seed) | 740.6 | 0.1200 | 2.71 |" in one and "±" not in one
    assert "| 621.9 ± 136.3 [485.6, 758.2] | 521.9 ± 136.3 | 0.1200 ± 0.1363 |" in three


def test_cheetah_study_finds_meta_dt_evaluations_at_dataset_max(tmp_path: Path) -> None:
    """The study script re-evaluates a Meta-DT cell at the study's fixed target when its eval file says
    ``"target": "dataset_max"``: the pattern it greps for is what lpdt's eval writer writes (and not a number)."""
    import re as _re

    from lpdt.utils import atomic_write_json

    script = (ROOT / "benchmarks" / "cheetah_study.sh").read_text()
    (pattern,) = _re.findall(r"grep -q '([^']+)' \"\$run/eval/last.json\"", script)
    atomic_write_json(tmp_path / "max.json", {"mean": 1.0, "target": "dataset_max", "tasks": [0]})
    atomic_write_json(tmp_path / "fixed.json", {"mean": 1.0, "target": 700.0, "tasks": [0]})
    grep = [subprocess.run(["grep", "-q", pattern, str(tmp_path / f)]).returncode for f in ("max.json", "fixed.json")]
    assert grep == [0, 1]
    assert "*_cheetah_dir_*) t=700" in script and "*_cheetah_vel_*) t=0" in script


def test_record_data_digests_writes_what_training_and_eval_would_have(tmp_path: Path, fake_data, monkeypatch) -> None:
    """A run from before the record: its digests written from the data (equal to a new run's), once."""
    import importlib.util
    import json

    import lpdt.train.loop as loop
    from lpdt.config import make_config
    from lpdt.runs import read_run_info

    spec = importlib.util.spec_from_file_location("rdd", ROOT / "scripts" / "record_data_digests.py")
    rdd = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rdd)
    monkeypatch.setattr(rdd, "load_prompts", fake_data.load_prompts)
    cfg = make_config(overrides=[f"runs_dir={tmp_path}", "name=r", "train.steps=1", "train.batch_per_task=1",
                                 "train.warmup_steps=0", "model.backbone.n_layer=1", "model.backbone.hidden=24",
                                 "model.backbone.n_head=3", "model.context_len=4", "model.prompt_len=2"])
    run = loop.train(cfg, progress=False)
    want = read_run_info(run).data_digests
    info = json.loads((run / "run.json").read_text())
    del info["data_digests"]
    (run / "run.json").write_text(json.dumps(info))
    (run / "eval").mkdir()
    (run / "eval" / "last.json").write_text(json.dumps({"run": "r", "tasks": [45, 46]}))
    lines = rdd.record(run)
    assert len(lines) == 2 and read_run_info(run).data_digests == want
    ev = json.loads((run / "eval" / "last.json").read_text())
    assert ev["prompt_digest"] == loop.episodes_digest({45: fake_data.prompts[45], 46: fake_data.prompts[46]})
    assert rdd.record(run) == []  # recorded: left as it is


def test_table1_cost_adds_up_a_cells_parts_and_the_committed_table(tmp_path: Path) -> None:
    """benchmarks/table1_cost.py: one run's seconds by part from its files (hand-computed), and on the committed
    Table 1 every cell costed once, the table's totals the sums of its rows."""
    import importlib.util
    import json

    spec = importlib.util.spec_from_file_location("table1_cost", ROOT / "benchmarks" / "table1_cost.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    run = tmp_path / "r"
    (run / "eval").mkdir(parents=True)
    recs = [{"step": 50, "steps_per_s": 1.0}, {"step": 50, "eval_return": 3.0, "eval_s": 7.0},
            {"step": 100, "steps_per_s": 2.0}, {"step": 0, "wm_train_s": 11.0},
            {"step": 100, "eval_return": 4.0, "eval_s": 5.0}]
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    (run / "eval" / "last.json").write_text(json.dumps({"timing": {"rollout_s": [10.0, 20.0, 30.0]}}))
    assert mod.cell_seconds(run) == pytest.approx({"train": 75.0, "stages": 11.0, "checks": 12.0, "eval": 60.0})
    (run / "metrics.jsonl").write_text(json.dumps({"step": 1, "eval_return": 0.0}) + "\n")
    assert mod.cell_seconds(run) is None  # no throughput records: not costed

    res = mod.sweep_costs(str(ROOT / "configs" / "sweeps" / "table1_cpu.yaml"), [f"runs_dir={ROOT / 'results'}"])
    assert res["cells_costed"] + res["cells_left"] == 135 and res["cells_costed"] >= 105  # every done cell costed
    seven = sum(r["cells"] for r in res["rows"] if not r["method"].startswith("lpdt-rein"))
    assert seven == 105 and res["cells_left"] <= 30  # the seven rows before LPDT-Rein complete; Rein cells come in
    assert res["total_hours"] == pytest.approx(sum(r["hours"] for r in res["rows"]))
    for r in res["rows"]:
        assert r["hours"] == pytest.approx(sum(r["parts_hours"].values())) and r["hours"] > 0
    table = mod.markdown(res)
    assert table.splitlines()[0].startswith("| method | ant_dir | cheetah_dir")
    assert f"| {res['total_hours']:.2f} |" in table


def test_fair_test_script_evaluates_every_step_at_target_1500_once_and_exports(tmp_path: Path) -> None:
    """benchmarks/fair_test.sh budget, with a stand-in lpdt that logs its calls: the sweep, then a target-1500
    evaluation of each evaluated step that lacks one (last and 5000 here, not 2000), the export, the report."""
    import os
    import shutil

    root = tmp_path / "study"
    (root / "scripts").mkdir(parents=True)
    shutil.copy(ROOT / "scripts" / "export_results.sh", root / "scripts")
    run = root / "runs" / "budget-cheetah-dir-cpu" / "lpdt-classifier_x_s0"
    (run / "eval").mkdir(parents=True)
    (run / "config.yaml").write_text("{}\n")
    for name in ("last", "2000", "2000_target1500", "5000"):
        (run / "eval" / f"{name}.json").write_text('{"mean": 1.0}')
    log = tmp_path / "calls.txt"
    fake = tmp_path / "lpdt"
    fake.write_text(f'#!/usr/bin/env bash\necho "$*" >> {log}\n')
    fake.chmod(0o755)
    env = {**os.environ, "STUDY_ROOT": str(root), "LPDT": str(fake)}
    res = subprocess.run(["bash", str(ROOT / "benchmarks" / "fair_test.sh"), "budget", "sweep.workers=1"], env=env,
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    calls = log.read_text().splitlines()
    assert calls[0] == "sweep -c configs/sweeps/budget_cheetah_dir_cpu.yaml sweep.workers=1"
    evals = sorted(c for c in calls if c.startswith("eval "))
    rel = run.relative_to(root)
    assert evals == [f"eval {rel} eval.checkpoint={s} eval.target=1500 eval.label=target1500" for s in ("5000", "last")]
    assert calls[-1].startswith("report --runs-dir results/budget-cheetah-dir-cpu --table all")
    assert (root / "results" / "budget-cheetah-dir-cpu" / run.name / "eval" / "2000.json").is_file()
    bad = subprocess.run(["bash", str(ROOT / "benchmarks" / "fair_test.sh"), "nope"], env=env, capture_output=True,
                         text=True)
    assert bad.returncode == 2 and "unknown piece nope" in bad.stderr


def test_the_csro_oracle_arm_runs_csros_own_update_on_the_true_task_vector(tmp_path: Path, point_data) -> None:
    """benchmarks/context_oracle.py's ``csro-oracle`` arm: every context's task vector is its task's true vector
    (what enters the actor and the critics is ``cat(s, vectors[task])``), the encoder's step moves nothing, and the
    value check reads Q in reward units (divided by the reward scale)."""
    import dataclasses
    import importlib.util

    import numpy as np
    import torch

    import lpdt.train.loop as loop
    from lpdt.learners import get_learner
    from tests.learners.test_context_learners import _cfg

    spec = importlib.util.spec_from_file_location("context_oracle", ROOT / "benchmarks" / "context_oracle.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    cfg = _cfg(tmp_path, "csro")
    learner = get_learner(cfg)
    sampler, info = loop.make_sampler(cfg)
    n_tasks = len(sampler.table.tasks)
    vectors = np.arange(n_tasks * 2, dtype=np.float32).reshape(n_tasks, 2) * 0.5 + 0.25  # [n_train, 2]
    c = dataclasses.replace(cfg.model.csro, z_dim=2)
    low, high = (torch.from_numpy(b.copy()) for b in learner.run_action_map(cfg, info, "csro").net_box)
    model = mod.OracleCSRO(vectors, c, info.obs_dim, info.act_dim, low, high)
    batch = sampler.sample_torch()
    torch.testing.assert_close(model.task_vector(batch), torch.from_numpy(vectors)[batch["task"]])
    seen = []
    model.qf.register_forward_pre_hook(lambda m, args: seen.append(args[0].detach().clone()))
    encoder_before = {k: v.clone() for k, v in model.encoder.state_dict().items()}
    update = learner.make_update(cfg, model, learner.make_optimizer(model, cfg), torch.device("cpu"))
    parts, _ = update(batch)
    assert np.isfinite(float(parts["loss"]))
    T, B = batch["obs"].shape[:2]
    want = torch.cat([batch["obs"], torch.from_numpy(vectors)[batch["task"]].unsqueeze(1).expand(T, B, 2)], -1)
    torch.testing.assert_close(seen[0], want.reshape(T * B, -1))
    for k, v in model.encoder.state_dict().items():
        torch.testing.assert_close(v, encoder_before[k], rtol=0, atol=0)
    x = want.reshape(T * B, -1)[:3]
    a = torch.zeros(3, info.act_dim)
    plain = mod.OraclePolicy(model.actor, model.qf, vectors[:3], None, 0.99)
    scaled = mod.OraclePolicy(model.actor, model.qf, vectors[:3], None, 0.99, q_scale=5.0)
    with torch.no_grad():
        np.testing.assert_allclose(scaled._q(x, a), plain._q(x, a) / 5.0, rtol=1e-6)


def _corro_negatives():
    import importlib.util

    spec = importlib.util.spec_from_file_location("corro_negatives", ROOT / "benchmarks" / "corro_negatives.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("family", ["point_robot", "cheetah_vel", "cheetah_dir"])
def test_corro_negatives_relabels_a_transition_to_the_reward_another_task_gives_it(family: str) -> None:
    """benchmarks/corro_negatives.py's ``relabel_rewards``: the same actions from the same reset in two tasks' envs
    (the dynamics do not depend on the task) give the same (s, a, s'), and each env's reward is the relabelled
    reward under its task's vector."""
    import numpy as np

    from lpdt.envs import get_family

    mod = _corro_negatives()
    fam = get_family(family)
    tasks = list(fam.train_tasks)[:2] if family != "cheetah_dir" else [0, 1]
    vectors = np.stack([fam.sac_task_vector(t) for t in tasks]).astype(np.float64)
    low, high = fam.action_bounds()
    acts = np.random.default_rng(0).uniform(low, high, (6, len(low)))
    rows = {}
    for t in tasks:
        env = fam.make_env(t)
        s, _ = env.reset(seed=3)
        rows[t] = []
        for a in acts:
            s2, r, *_ = env.step(a)
            rows[t].append((s, a, s2, r))
            s = s2
        env.close()
    obs, act, nxt = (np.array([row[i] for row in rows[tasks[0]]]) for i in range(3))
    np.testing.assert_allclose(np.array([row[2] for row in rows[tasks[1]]]), nxt)  # the same dynamics
    rel = mod.relabel_rewards(family, obs, act, nxt, vectors)  # [6, 2]
    for j, t in enumerate(tasks):
        np.testing.assert_allclose(rel[:, j], [row[3] for row in rows[t]], rtol=1e-5, atol=1e-5)
    assert not np.allclose(rel[:, 0], rel[:, 1])
    with pytest.raises(ValueError, match="ant_dir"):
        mod.relabel_rewards("ant_dir", obs, act, nxt, vectors)


def test_corro_negatives_relabel_negatives_never_take_the_querys_own_task() -> None:
    """The ``relabel`` arm's negatives: the query's own (s', a's reward under other tasks only: with three
    Point-robot goals and every query of task 1, each negative's reward is task 0's or task 2's at that s')."""
    import numpy as np
    import torch

    from lpdt.methods.context.common import ActionMap

    mod = _corro_negatives()
    goals = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    nxt = torch.tensor([[0.2, 0.3], [0.5, -0.1]])
    q = {"obs": torch.zeros(2, 2), "act": torch.zeros(2, 2), "next_obs": nxt}
    amap = ActionMap([-0.1, -0.1], [0.1, 0.1], units="unit")
    r, s2 = mod.relabel_negatives("point_robot", amap, goals, q, np.array([1, 1]), 64, torch.Generator().manual_seed(0))
    assert r.shape == (2, 64, 1) and torch.equal(s2, nxt.unsqueeze(1).expand(-1, 64, -1))
    d = -np.linalg.norm(nxt.numpy()[:, None] - goals[None], axis=-1)  # [2, 3]
    for i in range(2):
        got = r[i, :, 0].numpy()
        near = np.isclose(got[:, None], d[i][None], atol=1e-5)  # [64, 3]: which task's reward each negative is
        assert near.any(1).all() and not near[:, 1].any() and near[:, 0].any() and near[:, 2].any()


def test_corro_negatives_script_measures_a_tiny_cell(tmp_path: Path, point_data) -> None:
    """The script end to end on a tiny trained CORRO cell: the data measures, the cell's CVAE and encoder read from
    its checkpoint, and each arm's curve, final loss against ln(1 + negatives_n) and code accuracy."""
    import json
    import math

    import lpdt.train.loop as loop
    from tests.learners.test_context_learners import _cfg

    mod = _corro_negatives()
    cfg = _cfg(tmp_path, "corro")
    run = loop.train(cfg, progress=False)
    out = tmp_path / "neg.json"
    assert mod.main([str(run), "--steps", "4", "--log-every", "2", "--arms", "cvae", "relabel", "relabel-std",
                     "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["chance"] == pytest.approx(math.log(1 + cfg.model.corro.negatives_n))
    assert res["data"]["relabel_own_task_max_abs_error"] > 0.1  # these test rewards are not Point-robot's
    assert len(res["data"]["cvae_kl_per_latent"]) == cfg.model.corro.cvae_latent
    assert 0.0 <= res["cell_encoder"]["pre_norm_share_along_mean_direction"] <= 1.0 + 1e-6
    assert set(res["arms"]) == {"cvae", "relabel", "relabel-std"}
    for arm in res["arms"].values():
        assert [p["step"] for p in arm["curve"]] == [2, 4] and math.isfinite(arm["final_loss"])
        assert 0.0 <= arm["task_accuracy"] <= 1.0 and arm["chance_accuracy"] == pytest.approx(1 / 45)

"""Training loop: optimiser groups, every trainable tensor moves, checkpoints, resume."""

import json

import numpy as np
import pytest
import torch

import lpdt.methods.dt.learner as dtl
import lpdt.train.loop as loop
from lpdt.config import make_config
from lpdt.errors import ConfigError, DataError
from lpdt.methods.dt.losses import total_loss
from lpdt.runs import load_run
from lpdt.runs.checkpoint import find_checkpoint, save_checkpoint
from tests.conftest import make_episodes


def tiny_cfg(tmp_path, *extra):
    return make_config(overrides=[
        f"runs_dir={tmp_path}/runs", "name=t", "train.steps=6", "train.batch_per_task=1", "train.warmup_steps=2",
        "train.log_every=1", "train.ckpt_every=3", "model.backbone.n_layer=1", "model.backbone.hidden=24",
        "model.backbone.n_head=3", "model.context_len=4", "model.prompt_len=2", *extra,
    ])


def _losses(run_dir):
    return [r["loss"] for r in loop.read_metrics(run_dir / "metrics.jsonl") if "loss" in r]


def assert_timestep_rows_trained(model, before, batches):
    """The timestep tables: the rows of the timesteps that ``batches`` use (unmasked steps) moved, every other
    row stayed put (no gradient, no weight decay; 45 tasks' windows often use every step of the trajectory)."""
    tables = [n for n, p in model.named_parameters() if n.endswith("timestep.weight") and p.requires_grad]
    assert any(n.startswith("traj_embed.") for n in tables) and any(n.startswith("prompt_embed.") for n in tables)
    for n in tables:
        key = "prompt_" if n.startswith("prompt_embed.") else ""
        used = torch.unique(torch.cat([b[f"{key}timesteps"][b[f"{key}mask"].bool()] for b in batches]))
        after = dict(model.named_parameters())[n].detach()
        moved = (before[n] != after).any(dim=1)  # [max_timestep]
        assert moved[used].all(), f"{n}: rows {used[~moved[used]].tolist()} of timesteps in the batch did not train"
        unused = torch.ones_like(moved)
        unused[used] = False
        assert not moved[unused].any(), f"{n}: rows {unused.nonzero().flatten().tolist()} of timesteps not in the " \
                                        "batch changed"


@pytest.mark.parametrize("reg", ["none", "classifier", "infonce"])
def test_one_step_changes_every_trainable_tensor(tmp_path, fake_data, reg):
    cfg = tiny_cfg(tmp_path, f"model.reg={reg}", "train.lr=1e-2")
    sampler, info = loop.make_sampler(cfg)
    model = loop.build_model(cfg, info)
    before = {n: p.detach().clone() for n, p in model.named_parameters()}
    opt = loop.make_optimizer(model, cfg)
    batch = sampler.sample_torch()
    loss, _ = total_loss(model(batch), batch, cfg.model)
    loss.backward()
    opt.step()
    for n, p in model.named_parameters():
        if p.requires_grad:
            if n.startswith("traj_embed.timestep") or n.startswith("prompt_embed.timestep"):
                continue  # rows of unseen timesteps stay put; checked below on the used rows
            assert not torch.equal(before[n], p.detach()), f"{n} did not train"
    assert_timestep_rows_trained(model, before, [batch])
    if reg != "none":
        assert any(n.startswith("prompt_encoder") for n, _ in model.named_parameters())


def test_separate_lm_learning_rate_is_applied(tmp_path, fake_data):
    cfg = tiny_cfg(tmp_path, "train.lr=1e-3", "train.lm_lr=5e-5")
    sampler, info = loop.make_sampler(cfg)
    model = loop.build_model(cfg, info)
    opt = loop.make_optimizer(model, cfg)
    lrs = {g["name"]: g["lr"] for g in opt.param_groups}
    assert lrs == {"new": 1e-3, "lm": 5e-5}
    lm_ids = {id(p) for p in model.backbone.parameters()}
    new_group = next(g for g in opt.param_groups if g["name"] == "new")
    assert not any(id(p) in lm_ids for p in new_group["params"])
    sched = dtl.warmup_schedule(opt, 4)
    opt.step()
    sched.step()
    lrs = {g["name"]: g["lr"] for g in opt.param_groups}
    assert np.isclose(lrs["new"], 1e-3 * 2 / 4) and np.isclose(lrs["lm"], 5e-5 * 2 / 4)


def test_same_seed_same_first_losses(tmp_path, fake_data):
    a = loop.train(tiny_cfg(tmp_path, "name=a"), progress=False)
    b = loop.train(tiny_cfg(tmp_path, "name=b"), progress=False)
    c = loop.train(tiny_cfg(tmp_path, "name=c", "train.seed=1"), progress=False)
    assert _losses(a) == _losses(b)
    assert _losses(a) != _losses(c)


def test_init_seed_follows_the_training_seed_and_is_stored(tmp_path, fake_data):
    import yaml

    runs = {seed: loop.train(tiny_cfg(tmp_path, f"name=s{seed}", f"train.seed={seed}", "train.steps=1"),
                             progress=False) for seed in (0, 1)}
    saved = {s: yaml.safe_load((r / "config.yaml").read_text())["model"]["backbone"]["init_seed"]
             for s, r in runs.items()}
    assert saved == {0: 0, 1: 1}  # None resolved to the training seed and written down
    sampler, info = loop.make_sampler(tiny_cfg(tmp_path))
    b0 = loop.build_model(tiny_cfg(tmp_path, "train.seed=0"), info).backbone.state_dict()
    b1 = loop.build_model(tiny_cfg(tmp_path, "train.seed=1"), info).backbone.state_dict()
    assert any(not torch.equal(b0[k], b1[k]) for k in b0), "training seeds must differ in initialisation"
    pinned = loop.build_model(tiny_cfg(tmp_path, "train.seed=1", "model.backbone.init_seed=0"), info)
    assert all(torch.equal(pinned.backbone.state_dict()[k], b0[k]) for k in b0)


def test_quality_and_ratio_reach_the_sampler_from_real_minari_files(tmp_path, monkeypatch):
    """No stub: real datasets written by the storage layer, read through make_sampler."""
    from lpdt.data.storage import PROMPT, write_task_dataset
    from lpdt.envs.point_robot import PointRobotFamily
    from tests.conftest import make_episodes

    class ThreeTasks(PointRobotFamily):
        train_tasks, test_tasks = [0, 1], [2]

    fam = ThreeTasks()
    monkeypatch.setattr(loop, "family_from_config", lambda cfg: fam)
    data = tmp_path / "data"
    made = {}
    for q, seed in (("expert", 0), ("medium", 1), (PROMPT, 2)):
        eps = make_episodes([0, 1], n_eps=4, T=20, obs_dim=2, act_dim=2, seed=seed)
        made[q] = eps
        for t in (0, 1):
            write_task_dataset(data, fam, t, q, eps[t], {})
    cfg = tiny_cfg(tmp_path, f"data_dir={data}", "train.quality=medium", "train.ratio=0.5")
    sampler, info = loop.make_sampler(cfg)
    assert info.train_tasks == [0, 1]
    table = sampler.data
    first_obs = {float(table.states[i, 1]) for i in table.ep_start}  # first state of every loaded episode
    want = {float(e.observations[0, 1]) for t in (0, 1) for e in made["medium"][t][:2]}
    assert list(table.task_ep_count) == [2, 2] and first_obs == want  # medium; ratio 0.5 of 4 episodes


def test_resume_continues_the_same_loss_curve(tmp_path, fake_data):
    full = loop.train(tiny_cfg(tmp_path, "name=full"), progress=False)
    part = loop.train(tiny_cfg(tmp_path, "name=part", "train.steps=3"), progress=False)
    # a crash after step 3's checkpoint may leave extra metric lines, the last one torn by a
    # kill -9 mid-write: resume must drop them all
    with open(part / "metrics.jsonl", "a") as f:
        f.write(json.dumps({"step": 4, "loss": 123.0}) + "\n" + '{"step": 5, "lo')
    cfg = loop.resume_config(part, ["train.steps=6"])
    loop.train(cfg, resume=True, progress=False)
    assert _losses(part) == pytest.approx(_losses(full), rel=1e-6, abs=1e-7)
    assert find_checkpoint(part).name == "step_00000006"


def test_each_training_record_says_how_many_torch_threads_made_its_rate(tmp_path, fake_data):
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        run = loop.train(tiny_cfg(tmp_path, "name=t1"), progress=False)
    finally:
        torch.set_num_threads(before)
    recs = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    rated = [r for r in recs if "steps_per_s" in r]
    assert rated and all(r["threads"] == 1 for r in rated)


def test_a_run_killed_before_its_first_checkpoint_restarts_cleanly(tmp_path, fake_data):
    full = loop.train(tiny_cfg(tmp_path, "name=full"), progress=False)
    dead = tmp_path / "runs" / "dead"
    (dead / "checkpoints" / ".step_00000003.abc.tmp").mkdir(parents=True)  # killed mid-save
    (dead / "checkpoints" / ".step_00000003.abc.tmp" / "model.safetensors").write_bytes(b"half")
    (dead / "metrics.jsonl").write_text(json.dumps({"step": 1, "loss": 9.0}) + "\n" + '{"step": 2, "lo')
    for resume in (False, True):
        if resume:  # the same crash, then a restart through --resume
            (dead / "checkpoints" / "last.json").unlink()
            for p in (dead / "checkpoints").glob("step_*"):
                import shutil

                shutil.rmtree(p)
            (dead / "metrics.jsonl").write_text(json.dumps({"step": 1, "loss": 9.0}) + "\n")
            loop.train(loop.resume_config(dead), resume=True, progress=False)
        else:
            loop.train(tiny_cfg(tmp_path, "name=dead"), progress=False)
        steps = [json.loads(ln)["step"] for ln in (dead / "metrics.jsonl").read_text().splitlines()]
        assert steps == [1, 2, 3, 4, 5, 6]  # no duplicates, no torn line
        assert _losses(dead) == pytest.approx(_losses(full), rel=1e-6, abs=1e-7)
        assert not list((dead / "checkpoints").glob(".step_*"))  # the stale temporary folder is gone


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")
def test_cuda_resume_continues_the_same_loss_curve(tmp_path, fake_data):
    full = loop.train(tiny_cfg(tmp_path, "name=full", "device=cuda", "train.amp=none"), progress=False)
    part = loop.train(tiny_cfg(tmp_path, "name=part", "device=cuda", "train.amp=none", "train.steps=3"),
                      progress=False)
    loop.train(loop.resume_config(part, ["train.steps=6"]), resume=True, progress=False)
    assert _losses(part) == pytest.approx(_losses(full), rel=1e-5, abs=1e-6)


def test_cuda_rng_state_is_saved_and_restored(tmp_path, fake_data, monkeypatch):
    """CPU-only machines: the CUDA RNG path is exercised with a stand-in torch.cuda."""
    import lpdt.runs.checkpoint as ck

    cfg = tiny_cfg(tmp_path)
    sampler, info = loop.make_sampler(cfg)
    model = loop.build_model(cfg, info)
    opt = loop.make_optimizer(model, cfg)
    state = torch.arange(16, dtype=torch.uint8)
    restored = {}
    monkeypatch.setattr(ck.torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(ck.torch.cuda, "is_initialized", lambda: True)
    monkeypatch.setattr(ck.torch.cuda, "get_rng_state_all", lambda: [state])
    monkeypatch.setattr(ck.torch.cuda, "device_count", lambda: 1)
    monkeypatch.setattr(ck.torch.cuda, "set_rng_state", lambda st, i: restored.__setitem__(i, st.clone()))
    path = save_checkpoint(tmp_path / "r", 1, model, opt)
    ck.load_training_state(path, opt, None, device="cuda")
    assert 0 in restored and torch.equal(restored[0], state)


def test_training_refuses_to_overwrite_a_run(tmp_path, fake_data):
    loop.train(tiny_cfg(tmp_path), progress=False)
    with pytest.raises(ConfigError, match="--resume"):
        loop.train(tiny_cfg(tmp_path), progress=False)


def test_checkpoint_write_is_atomic(tmp_path, fake_data, monkeypatch):
    cfg = tiny_cfg(tmp_path)
    sampler, info = loop.make_sampler(cfg)
    model = loop.build_model(cfg, info)
    import lpdt.runs.checkpoint as ck

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(ck, "save_file", boom)
    with pytest.raises(OSError):
        save_checkpoint(tmp_path / "r", 5, model)
    assert not (tmp_path / "r" / "checkpoints" / "step_00000005").exists()
    assert list((tmp_path / "r" / "checkpoints").glob(".*")) == []
    with pytest.raises(DataError, match="no checkpoint"):
        find_checkpoint(tmp_path / "r")


def test_corrupt_checkpoint_is_a_clear_error(tmp_path, fake_data):
    run = loop.train(tiny_cfg(tmp_path), progress=False)
    (find_checkpoint(run) / "model.safetensors").write_bytes(b"garbage")
    with pytest.raises(DataError, match="unreadable"):
        load_run(run)


def test_tensorboard_is_opt_in(tmp_path, fake_data):
    pytest.importorskip("tensorboard")
    run = loop.train(tiny_cfg(tmp_path, "name=tb", "train.tensorboard=true"), progress=False)
    assert list((run / "tb").glob("events.out.tfevents.*"))
    run = loop.train(tiny_cfg(tmp_path, "name=notb"), progress=False)
    assert not (run / "tb").exists()


def test_runs_record_their_task_params_and_old_run_json_still_loads(tmp_path, fake_data):
    from lpdt.envs import get_family

    run = loop.train(tiny_cfg(tmp_path), progress=False)
    saved = json.loads((run / "run.json").read_text())
    assert saved["task_params"]["45"] == get_family("point_robot").task_params(45) and saved["tasks_file"] is None
    old = {k: v for k, v in saved.items() if k not in ("task_params", "tasks_file")}  # a run.json of before
    (run / "run.json").write_text(json.dumps(old))
    _, _, info = load_run(run)
    assert info.task_params == {} and info.tasks_file is None


def test_eval_of_a_run_whose_family_tasks_changed_is_a_data_error(tmp_path, fake_data):
    import yaml

    from lpdt.eval.evaluate import evaluate_run

    run = loop.train(tiny_cfg(tmp_path), progress=False)
    np.save(tmp_path / "task_goals.npy", np.full((50, 2), 0.5))
    saved = yaml.safe_load((run / "config.yaml").read_text())
    (run / "config.yaml").write_text(yaml.safe_dump({**saved, "family_tasks": str(tmp_path / "task_goals.npy")}))
    with pytest.raises(DataError, match=r"was trained for other task parameters .*task 0"):
        evaluate_run(run, save=False)


def test_training_on_data_of_other_task_params_is_a_data_error(tmp_path, monkeypatch):
    import copy

    import lpdt.envs
    from lpdt.data.storage import write_task_dataset
    from lpdt.envs import get_family

    small = copy.copy(get_family("point_robot"))
    small.train_tasks, small.test_tasks = [0, 1], [45]
    monkeypatch.setitem(lpdt.envs._CACHE, "point_robot", small)
    goals = tmp_path / "task_goals.npy"
    np.save(goals, np.random.default_rng(1).uniform(-1, 1, (50, 2)))
    filed = get_family("point_robot", tasks_file=goals)
    eps = make_episodes([0, 1], n_eps=2, T=20, obs_dim=2, act_dim=2)
    for t in (0, 1):
        for q in ("expert", "prompt"):
            write_task_dataset(tmp_path / "data", filed, t, q, eps[t])
    with pytest.raises(DataError, match="collected for other task parameters"):
        loop.make_sampler(tiny_cfg(tmp_path, f"data_dir={tmp_path}/data"))
    _, info = loop.make_sampler(tiny_cfg(tmp_path, f"data_dir={tmp_path}/data", f"family_tasks={goals}"))
    assert info.tasks_file == {"path": str(goals), "sha256": filed.tasks_sha256}
    assert info.task_params["1"] == filed.task_params(1)


def test_eval_every_logs_learning_curves_without_changing_training(tmp_path, fake_data, monkeypatch):
    import lpdt.eval.evaluate as ev

    monkeypatch.setattr(ev, "load_prompts", fake_data.load_prompts)
    plain = loop.train(tiny_cfg(tmp_path, "name=plain"), progress=False)
    curved = loop.train(tiny_cfg(tmp_path, "name=curved", "train.eval_every=4", "eval.curve_episodes=2",
                                 "eval.seeds=[3,4]"), progress=False)
    recs = loop.read_metrics(curved / "metrics.jsonl")
    evals = [r for r in recs if "eval_return" in r]
    assert [r["step"] for r in evals] == [4, 6]  # every 4 steps and at the last one
    assert all(r["eval_episodes"] == 2 and r["eval_seed"] == 3 for r in evals)
    assert set(evals[0]["eval_per_task"]) == {"45", "46", "47", "48", "49"}
    assert np.isclose(evals[-1]["eval_return"], np.mean(list(evals[-1]["eval_per_task"].values())))
    assert _losses(plain) == [r["loss"] for r in recs if "loss" in r]  # the curve does not perturb training


def test_default_run_names_are_unique_per_config(tmp_path):
    base = ["runs_dir=x"]
    a = loop.run_name(make_config(overrides=base + ["train.lr=1e-4"]))
    b = loop.run_name(make_config(overrides=base + ["train.lr=3e-4"]))
    s1 = loop.run_name(make_config(overrides=base + ["train.lr=1e-4", "train.seed=1"]))
    longer = loop.run_name(make_config(overrides=base + ["train.lr=1e-4", "train.steps=99"]))
    assert a != b  # differ only in lr: two folders
    assert a.rsplit("_s", 1)[0] == s1.rsplit("_s", 1)[0] and a.endswith("_s0") and s1.endswith("_s1")
    assert a == longer  # a longer budget continues the same run


def test_wandb_offline_logs_config_and_metrics(tmp_path, fake_data, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_SILENT", "true")
    run = loop.train(tiny_cfg(tmp_path, "name=wb", "train.wandb=true", "train.lr=0.0042"), progress=False)
    offline = list((run / "wandb").glob("offline-run-*"))
    assert len(offline) == 1
    import time

    for _ in range(100):  # W&B's service process may still be flushing its offline record log
        stream = b"".join(p.read_bytes() for p in offline[0].glob("run-*.wandb"))
        if b"grad_norm" in stream:
            break
        time.sleep(0.1)
    assert b"0.0042" in stream and b"warmup_steps" in stream  # the resolved config as hyperparameters
    assert b"action_mse" in stream and b"grad_norm" in stream  # the metrics


def test_run_json_records_its_data_and_a_resume_on_other_data(tmp_path, fake_data, capsys):
    """run.json names the data a run learnt from (the digest of its training episodes and prompt sets); a resume
    on the same data keeps the one entry, a resume on data collected again adds one and warns, a resume of a run
    older than the record puts "unknown" first."""
    from lpdt.data.storage import episodes_digest
    from lpdt.runs import UNKNOWN_DATA, read_run_info

    run = loop.train(tiny_cfg(tmp_path, "train.steps=3"), progress=False)
    want = episodes_digest({t: fake_data.by_quality["expert"][t] for t in range(45)},
                           {t: fake_data.prompts[t] for t in range(45)})
    assert read_run_info(run).data_digests == [want]
    loop.train(loop.resume_config(run, ["train.steps=4"]), resume=True, progress=False)
    assert read_run_info(run).data_digests == [want]
    assert "differ" not in capsys.readouterr().err
    fake_data.by_quality["expert"][7][0].rewards[3] += 1e-3  # collected again: one reward differs
    loop.train(loop.resume_config(run, ["train.steps=5"]), resume=True, progress=False)
    got = read_run_info(run).data_digests
    assert got[0] == want and len(got) == 2 and got[1] != want
    assert "resuming" in (err := capsys.readouterr().err) and "data that differ" in err and want[:12] in err
    info = json.loads((run / "run.json").read_text())
    del info["data_digests"]  # a run.json from before the record
    (run / "run.json").write_text(json.dumps(info))
    loop.train(loop.resume_config(run, ["train.steps=6"]), resume=True, progress=False)
    assert read_run_info(run).data_digests == [UNKNOWN_DATA, got[1]]


def test_resume_refuses_a_run_whose_checkpoints_are_gone(tmp_path, fake_data):
    """A run whose checkpoints/ was deleted would restart at step 0 and overwrite its log: refused, log intact."""
    import shutil

    run = loop.train(tiny_cfg(tmp_path), progress=False)
    (run / "eval").mkdir()
    (run / "eval" / "last.json").write_text("{}")
    log = (run / "metrics.jsonl").read_text()
    shutil.rmtree(run / "checkpoints")
    with pytest.raises(DataError, match=r"checkpoints are gone .* logs training to step 6 .*Restore"):
        loop.train(loop.resume_config(run), resume=True, progress=False)
    assert (run / "metrics.jsonl").read_text() == log
    # step folders left but their pointer lost: the pointer to write is named, nothing is touched
    run2 = loop.train(tiny_cfg(tmp_path, "name=t2"), progress=False)
    (run2 / "checkpoints" / "last.json").unlink()
    log2 = (run2 / "metrics.jsonl").read_text()
    with pytest.raises(DataError, match='write {"step": 6, "path": "step_00000006"} into it'):
        loop.train(loop.resume_config(run2), resume=True, progress=False)
    assert (run2 / "metrics.jsonl").read_text() == log2


def test_resume_refuses_overrides_that_change_the_run(tmp_path, fake_data):
    run = loop.train(tiny_cfg(tmp_path), progress=False)
    saved = (run / "config.yaml").read_text()
    with pytest.raises(ConfigError, match=r"model.reg would change it \(model.reg: 'none' -> 'infonce'\)"):
        loop.resume_config(run, ["model.reg=infonce"])
    with pytest.raises(ConfigError, match="train.seed"):
        loop.resume_config(run, ["train.seed=3"])
    loop.resume_config(run, ["train.steps=9", "eval.episodes=2", "train.log_every=3", f"data_dir={tmp_path}"])
    # fewer steps than the run has: said, and the saved config (6 steps) is not rewritten to claim 3
    with pytest.raises(ConfigError, match=r"already trained to step 6, past train.steps=3.*eval.checkpoint=3"):
        loop.train(loop.resume_config(run, ["train.steps=3"]), resume=True, progress=False)
    assert (run / "config.yaml").read_text() == saved


def test_damaged_run_files_are_one_error_naming_the_file_and_the_fix(tmp_path, fake_data):
    run = loop.train(tiny_cfg(tmp_path), progress=False)
    ptr = run / "checkpoints" / "last.json"
    good = ptr.read_text()
    ptr.write_text('{"step": 6, "pa')  # torn
    with pytest.raises(DataError, match=r"last.json is damaged .*eval.checkpoint=6 \(saved: 3, 6\)"):
        load_run(run)
    log = (run / "metrics.jsonl").read_text()
    with pytest.raises(DataError, match="last.json is damaged"):
        loop.train(loop.resume_config(run, ["train.steps=9"]), resume=True, progress=False)
    assert (run / "metrics.jsonl").read_text() == log
    ptr.write_text(json.dumps({"step": 7, "path": "step_00000007"}))  # points at a folder that is gone
    with pytest.raises(DataError, match=r"step_00000007, which is gone; evaluate a saved step with eval.checkpoint=6"):
        load_run(run)
    ptr.write_text(good)
    (find_checkpoint(run) / "model.safetensors").write_bytes(b"garbage")
    with pytest.raises(DataError, match=r"unreadable .*eval.checkpoint=3 \(saved: 3\).*"
                                        r'write {"step": 3, "path": "step_00000003"}'):
        load_run(run)
    (run / "run.json").write_text('{"family": "po')
    with pytest.raises(DataError, match=r"run.json is damaged .*lpdt train --resume"):
        load_run(run)
    (run / "config.yaml").write_text("model: 3\n")  # valid YAML, not a config
    with pytest.raises(DataError, match=r"config.yaml: not a valid run config \(model is a section"):
        load_run(run)


def test_a_damaged_training_state_refuses_the_resume_and_changes_nothing(tmp_path, fake_data):
    run = loop.train(tiny_cfg(tmp_path), progress=False)
    (find_checkpoint(run) / "optim.safetensors").write_bytes(b"half")
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    with pytest.raises(DataError, match=r"cannot be resumed: its training state is unreadable .*step_00000003"):
        loop.train(loop.resume_config(run, ["train.steps=9"]), resume=True, progress=False)
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()} == before


def test_a_warm_up_longer_than_training_is_warned(tmp_path, fake_data, capsys):
    loop.train(tiny_cfg(tmp_path, "train.warmup_steps=10"), progress=False)
    assert "warning: train.warmup_steps=10 is longer than train.steps=6" in capsys.readouterr().err
    loop.train(tiny_cfg(tmp_path, "name=short", "train.warmup_steps=6"), progress=False)
    assert "warning" not in capsys.readouterr().err


# --------------------------------------------------------------------------- train.amp=fast


@pytest.mark.parametrize(("amp", "device", "fast_cpu", "want"), [
    ("auto", "cpu", True, "none"), ("auto", "cuda", False, "bf16"), ("fast", "cpu", True, "bf16"),
    ("fast", "cpu", False, "none"), ("fast", "cuda", False, "bf16"), ("bf16", "cpu", False, "bf16"),
    ("none", "cuda", True, "none"),
])
def test_resolve_amp_reads_the_cpus_bf16_flags_only_for_fast(monkeypatch, amp, device, fast_cpu, want):
    import lpdt.utils as ut

    monkeypatch.setattr(ut, "cpu_flags", lambda: {"avx2", "avx512f"} | ({"avx512_bf16"} if fast_cpu else set()))
    assert ut.resolve_amp(amp, device) == want


def _spy_step_precision(monkeypatch):
    """The ``train.amp`` every training step of the DT learner sees, and whether it ran under autocast."""
    seen = []
    real = dtl.train_step

    def spy(cfg, fwd, batch, *a, **k):
        seen.append((cfg.train.amp, dtl._autocast(cfg, torch.device("cpu")) is not None))
        return real(cfg, fwd, batch, *a, **k)

    monkeypatch.setattr(dtl, "train_step", spy)
    return seen


def test_amp_fast_is_decided_when_a_run_starts_recorded_and_kept_on_resume(tmp_path, fake_data, monkeypatch, capsys):
    import lpdt.utils as ut

    seen = _spy_step_precision(monkeypatch)
    monkeypatch.setattr(ut, "cpu_has_fast_bf16", lambda: True)  # started where bf16 is fast: bf16 steps
    run = loop.train(tiny_cfg(tmp_path, "train.amp=fast", "train.steps=3"), progress=False)
    assert json.loads((run / "run.json").read_text())["amp"] == "bf16"
    assert seen == [("bf16", True)] * 3
    assert "amp: fast" in (run / "config.yaml").read_text()  # the config keeps what was asked for
    seen.clear()
    monkeypatch.setattr(ut, "cpu_has_fast_bf16", lambda: False)  # resumed where it is not: still bf16, warned
    loop.train(loop.resume_config(run, ["train.steps=6"]), resume=True, progress=False)
    assert seen == [("bf16", True)] * 3 and json.loads((run / "run.json").read_text())["amp"] == "bf16"
    assert "trained in bf16 so far" in capsys.readouterr().err
    # the other way round: started in float32, it stays float32 on a bf16 machine
    seen.clear()
    other = loop.train(tiny_cfg(tmp_path, "name=o", "train.amp=fast", "train.steps=3"), progress=False)
    monkeypatch.setattr(ut, "cpu_has_fast_bf16", lambda: True)
    loop.train(loop.resume_config(other, ["train.steps=6"]), resume=True, progress=False)
    assert seen == [("none", False)] * 6 and json.loads((other / "run.json").read_text())["amp"] == "none"


def test_amp_fast_without_fast_bf16_is_float32_bit_for_bit(tmp_path, fake_data, monkeypatch):
    import lpdt.utils as ut

    monkeypatch.setattr(ut, "cpu_has_fast_bf16", lambda: False)
    a = loop.train(tiny_cfg(tmp_path, "name=a", "train.amp=fast"), progress=False)
    b = loop.train(tiny_cfg(tmp_path, "name=b", "train.amp=none"), progress=False)
    assert _losses(a) == _losses(b)


def test_bf16_steps_give_the_float32_loss_curve_within_bf16_rounding(tmp_path, fake_data):
    """The same tiny run in bf16 autocast and in float32: every logged loss within 3 % (bf16 keeps 8 bits of
    mantissa, ~0.4 % per op; the optimiser sees float32 master weights), and not bit-identical (it did run in
    bf16)."""
    cfg = ["train.steps=12", "train.ckpt_every=12", "model.backbone.hidden=48", "model.backbone.n_head=4"]
    a = _losses(loop.train(tiny_cfg(tmp_path, "name=a", "train.amp=none", *cfg), progress=False))
    b = _losses(loop.train(tiny_cfg(tmp_path, "name=b", "train.amp=bf16", *cfg), progress=False))
    assert len(a) == len(b) == 12 and a != b
    assert np.allclose(b, a, rtol=0.03), np.max(np.abs(np.array(b) / np.array(a) - 1))


# --------------------------------------------------------------------------- a run's config is never mended


def test_a_config_cut_short_is_damage_everywhere_and_resume_rewrites_only_what_it_changes(tmp_path, fake_data,
                                                                                         capsys, monkeypatch):
    import yaml

    import lpdt.eval.evaluate as ev
    from lpdt.cli import main
    from lpdt.report.load import load_runs
    from lpdt.runs import read_saved_config

    run = loop.train(tiny_cfg(tmp_path, "train.steps=3", "train.lr=0.001"), progress=False)
    path = run / "config.yaml"
    text = path.read_text()
    assert text.startswith("# lpdt run config: ") and " keys, names " in text.splitlines()[0]
    # a resume that changes train.steps changes that key and nothing else (no key filled in, nothing reordered)
    loop.train(loop.resume_config(run, ["train.steps=6"]), resume=True, progress=False)
    after = path.read_text()
    assert [a for a, b in zip(text.splitlines(), after.splitlines(), strict=True) if a != b] == ["  steps: 3"]
    assert yaml.safe_load(after)["train"]["steps"] == 6
    monkeypatch.setattr(ev, "load_prompts", fake_data.load_prompts)
    ev.evaluate_run(run, loop.replace(loop.resume_config(run).eval, episodes=1, seeds=(0,), label="x"))
    (run / "eval" / "last_x.json").rename(run / "eval" / "last.json")
    assert [r.name for r in load_runs([run.parent]).runs] == [run.name]
    # cut at a line boundary (the train section lost): every reader refuses it, naming what is missing
    lines = after.splitlines(keepends=True)
    cut = next(i for i, ln in enumerate(lines) if ln.startswith("train:"))
    path.write_text("".join(lines[:cut]))
    with pytest.raises(DataError, match=r"config.yaml: damaged \(\d+ key\(s\) missing: eval\.checkpoint") as e:
        read_saved_config(run)
    assert "does not fill in a run's missing settings with defaults" in str(e.value)
    damaged = path.read_text()
    with pytest.raises(DataError, match="damaged"):
        loop.train(loop.resume_config(run, ["train.steps=9"]), resume=True, progress=False)
    assert path.read_text() == damaged  # refused before anything was written
    assert [r for r in load_runs([run.parent]).runs if r.name == run.name] == []
    assert any("config.yaml: damaged" in n for n in load_runs([run.parent]).skipped)
    assert main(["eval", str(run)]) == 2 and "damaged" in capsys.readouterr().err


def test_a_config_without_the_marker_is_an_older_runs_and_is_read_as_before(tmp_path, fake_data):
    from lpdt.runs import read_run_config

    run = loop.train(tiny_cfg(tmp_path, "train.steps=3"), progress=False)
    path = run / "config.yaml"
    path.write_text("".join(path.read_text().splitlines(keepends=True)[1:]))  # as lpdt wrote it before the marker
    assert read_run_config(run).train.steps == 3
    loop.train(loop.resume_config(run, ["train.steps=6"]), resume=True, progress=False)
    assert read_run_config(run).train.steps == 6


def test_progress_lines_say_each_tenth_of_the_steps_with_the_time_left(tmp_path, fake_data, capsys):
    a = loop.train(tiny_cfg(tmp_path, "name=a", "train.steps=20", "train.ckpt_every=10"), progress="lines")
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("a: step ")]
    assert [ln.split()[2] for ln in lines] == [f"{s}/20" for s in range(2, 21, 2)]
    assert all("steps/s" in ln and " left)" in ln for ln in lines)
    b = loop.train(tiny_cfg(tmp_path, "name=b", "train.steps=20", "train.ckpt_every=10"), progress=False)
    assert _losses(a) == _losses(b)  # the lines change nothing


def test_a_run_another_process_is_training_is_refused_and_left_alone(tmp_path, fake_data, monkeypatch):
    """Two trainings of one run folder at once would interleave checkpoints and logs: the second gets RunBusy naming
    the holder and changes nothing; a run that fails before its first file leaves no folder (not even the lock)."""
    from lpdt.errors import RunBusy
    from tests.conftest import lock_held_elsewhere

    run = loop.train(tiny_cfg(tmp_path), progress=False)
    before = {p.relative_to(run): p.read_bytes() for p in run.rglob("*") if p.is_file() and p.name != loop.RUN_LOCK}
    with lock_held_elsewhere(run / loop.RUN_LOCK) as pid:
        with pytest.raises(RunBusy, match=f"being trained by pid {pid} on .*lpdt train --resume"):
            loop.train(loop.resume_config(run), resume=True, progress=False)
        with pytest.raises(RunBusy):
            loop.train(tiny_cfg(tmp_path, "train.steps=9"), progress=False)
    after = {p.relative_to(run): p.read_bytes() for p in run.rglob("*") if p.is_file() and p.name != loop.RUN_LOCK}
    assert after == before
    def no_data(cfg):
        raise DataError("no data")

    monkeypatch.setattr(loop, "make_sampler", no_data)
    with pytest.raises(DataError, match="no data"):
        loop.train(tiny_cfg(tmp_path, "name=nodata"), progress=False)
    assert not (tmp_path / "runs" / "nodata").exists()

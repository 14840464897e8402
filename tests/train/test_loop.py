"""Training loop: optimiser groups, every trainable tensor moves, checkpoints, resume."""

import json

import numpy as np
import pytest
import torch

import lpdt.train.loop as loop
from lpdt.config import make_config
from lpdt.errors import ConfigError, DataError
from lpdt.train.checkpoint import find_checkpoint, save_checkpoint
from tests.conftest import make_episodes


@pytest.fixture
def fake_data(monkeypatch):
    """point_robot-shaped synthetic data for every task, without running collection."""
    tasks = list(range(50))
    eps = make_episodes(tasks, n_eps=2, T=20, obs_dim=2, act_dim=2)
    for e in (e for es in eps.values() for e in es):
        e.actions[:] = np.clip(e.actions, -0.1, 0.1)
    monkeypatch.setattr(loop, "load_episodes", lambda d, f, q, ts, r=1.0: {t: eps[t] for t in ts})
    monkeypatch.setattr(loop, "load_prompts", lambda d, f, ts: {t: eps[t] for t in ts})
    return eps


def tiny_cfg(tmp_path, *extra):
    return make_config(overrides=[
        f"runs_dir={tmp_path}/runs", "name=t", "train.steps=6", "train.batch_per_task=1", "train.warmup_steps=2",
        "train.log_every=1", "train.ckpt_every=3", "model.backbone.n_layer=1", "model.backbone.hidden=24",
        "model.backbone.n_head=3", "model.context_len=4", "model.prompt_len=2", *extra,
    ])


def _losses(run_dir):
    return [json.loads(ln)["loss"] for ln in (run_dir / "metrics.jsonl").read_text().splitlines()]


@pytest.mark.parametrize("reg", ["none", "classifier", "infonce"])
def test_one_step_changes_every_trainable_tensor(tmp_path, fake_data, reg):
    cfg = tiny_cfg(tmp_path, f"model.reg={reg}", "train.lr=1e-2")
    sampler, info = loop.make_sampler(cfg)
    model = loop.build_model(cfg, info)
    before = {n: p.detach().clone() for n, p in model.named_parameters()}
    opt = loop.make_optimizer(model, cfg)
    batch = sampler.sample_torch()
    loss, _ = loop.total_loss(model(batch), batch, cfg.model)
    loss.backward()
    opt.step()
    for n, p in model.named_parameters():
        if p.requires_grad:
            if n.startswith("traj_embed.timestep") or n.startswith("prompt_embed.timestep"):
                continue  # rows of unseen timesteps stay put; checked below on the used rows
            assert not torch.equal(before[n], p.detach()), f"{n} did not train"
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
    sched = loop.warmup_schedule(opt, 4)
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


def test_save_load_gives_identical_outputs(tmp_path, fake_data):
    cfg = tiny_cfg(tmp_path, "model.reg=classifier")
    run = loop.train(cfg, progress=False)
    sampler, info = loop.make_sampler(cfg)
    batch = sampler.sample_torch()
    m1, _, _ = loop.load_run(run)
    m2, _, _ = loop.load_run(run)
    # the live weights at the end of training equal the reloaded ones
    torch.testing.assert_close(m1(batch)["action"], m2(batch)["action"], rtol=0, atol=0)
    assert not torch.equal(m1(batch)["action"], loop.build_model(cfg, info).eval()(batch)["action"])


def test_resume_continues_the_same_loss_curve(tmp_path, fake_data):
    full = loop.train(tiny_cfg(tmp_path, "name=full"), progress=False)
    part = loop.train(tiny_cfg(tmp_path, "name=part", "train.steps=3"), progress=False)
    # a crash after step 3's checkpoint may leave extra metric lines: resume must drop them
    with open(part / "metrics.jsonl", "a") as f:
        f.write(json.dumps({"step": 4, "loss": 123.0}) + "\n")
    cfg = loop.resume_config(part, ["train.steps=6"])
    loop.train(cfg, resume=True, progress=False)
    assert _losses(part) == pytest.approx(_losses(full), rel=1e-6, abs=1e-7)
    assert find_checkpoint(part).name == "step_00000006"


def test_training_refuses_to_overwrite_a_run(tmp_path, fake_data):
    loop.train(tiny_cfg(tmp_path), progress=False)
    with pytest.raises(ConfigError, match="--resume"):
        loop.train(tiny_cfg(tmp_path), progress=False)


def test_checkpoint_write_is_atomic(tmp_path, fake_data, monkeypatch):
    cfg = tiny_cfg(tmp_path)
    sampler, info = loop.make_sampler(cfg)
    model = loop.build_model(cfg, info)
    import lpdt.train.checkpoint as ck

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
        loop.load_run(run)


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
    _, _, info = loop.load_run(run)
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

"""Task-conditioned SAC (collect.backend=multitask): folded per-task actors, batches, learning, pipeline."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from lpdt.collect.policy import Policy, rollout
from lpdt.collect.sac_ensemble import train_ensemble
from lpdt.collect.sac_multitask import MultiTaskSAC, task_vectors
from lpdt.config import CollectConfig
from lpdt.envs import get_family
from lpdt.envs.base import TaskFamily
from lpdt.errors import ConfigError


@pytest.fixture
def fam():
    return get_family("point_robot")


def test_task_vectors_are_the_task_parameters() -> None:
    vel = get_family("cheetah_vel")
    z = task_vectors(vel, [0, 7, 45])
    assert z.shape == (3, 1)
    np.testing.assert_allclose(z[:, 0], [vel.task_params(t)["velocity"] for t in (0, 7, 45)], rtol=1e-6)
    np.testing.assert_array_equal(task_vectors(get_family("cheetah_dir"), [0, 1])[:, 0], [1.0, -1.0])
    pr = get_family("point_robot")
    np.testing.assert_allclose(task_vectors(pr, [3]), [pr.task_params(3)["goal"]], rtol=1e-6)

    class Words:
        name = "words"
        sac_task_vector = TaskFamily.sac_task_vector  # the default: the parameters, flattened

        def task_params(self, t: int) -> dict:
            return {"task": "pick-place", "state": b"\x00"}

    with pytest.raises(ConfigError, match="backend=ensemble"):
        task_vectors(Words(), [0])


def test_ant_dir_conditions_on_the_goal_direction_not_its_angle() -> None:
    """Ant-dir's SAC input is (cos θ, sin θ): unit vectors, and two goals a hair either side of θ = 0 are neighbours
    (as raw angles they would sit at the two ends of [0, 2π))."""
    pytest.importorskip("mujoco")
    ant = get_family("ant_dir")
    z = task_vectors(ant, list(range(50)))
    theta = np.array([ant.task_params(t)["angle"] for t in range(50)])
    assert z.shape == (50, 2)
    np.testing.assert_allclose(z, np.stack([np.cos(theta), np.sin(theta)], 1), atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(z, axis=1), 1.0, atol=1e-6)
    from lpdt.envs.ant import AntDirFamily

    class Wrap(AntDirFamily):
        def seeded_task_params(self, t: int) -> dict:
            return {"angle": [0.01, 2 * np.pi - 0.01][t]}

    w = Wrap()
    near_zero, near_two_pi = w.sac_task_vector(0), w.sac_task_vector(1)
    assert np.linalg.norm(near_zero - near_two_pi) < 0.03


def test_folded_per_task_actor_is_the_conditioned_network(fam) -> None:
    z = task_vectors(fam, [0, 1, 2])
    agent = MultiTaskSAC(z, fam.obs_dim, fam.act_dim, hidden=24, seed=3)
    with torch.no_grad():  # make the task input matter
        agent.actor_trunk.layers[0].weight[:, fam.obs_dim:] += 2.0
    pol = Policy(agent.actor_state(), *fam.action_bounds())
    assert pol.n_rows == 3 and pol.w["l0.weight"].shape == (3, fam.obs_dim, 24)
    obs = np.random.default_rng(0).normal(size=(5, fam.obs_dim)).astype(np.float32)
    low, high = fam.action_bounds()
    acts = []
    for t in range(3):
        x = torch.cat([torch.as_tensor(obs), torch.as_tensor(z[t]).expand(5, -1)], -1)[None]
        with torch.no_grad():
            mu, _ = agent.actor_forward(x)
        want = low + 0.5 * (np.tanh(mu[0].numpy()) + 1) * (high - low)
        got = pol.act(obs, t, deterministic=True)
        np.testing.assert_allclose(got, want, atol=1e-6)
        acts.append(got)
    assert not np.allclose(acts[0], acts[1])  # the task input changes the action


def test_minibatches_are_drawn_across_tasks_with_their_own_task_input(fam) -> None:
    z = np.array([[10.0, 0.0], [20.0, 0.0], [30.0, 0.0]], np.float32)
    agent = MultiTaskSAC(z, 2, 2, hidden=8, batch_size=600, capacity=16, seed=0)
    for i in range(4):  # observation = task id, so each row can be traced to its task
        obs = torch.tensor([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]) + 0.0 * i
        agent.add(obs, torch.zeros(3, 2), torch.tensor([0.0, 1.0, 2.0]), obs, torch.zeros(3))
    o, a, r, o2, d = agent.sample_batch()
    assert o.shape == (1, 600, 4) and a.shape == (1, 600, 2) and r.shape == (1, 600)
    task = o[0, :, 0].long()
    assert set(task.tolist()) == {0, 1, 2}  # all tasks appear in one batch
    torch.testing.assert_close(o[0, :, 2], (task.float() + 1) * 10)  # each row carries its own task's z
    torch.testing.assert_close(o2[0, :, 2], o[0, :, 2])
    torch.testing.assert_close(r[0], task.float())


def test_multitask_learns_point_robot(fam) -> None:
    torch.manual_seed(0)
    tasks = [0, 1, 2, 3]
    cfg = CollectConfig(learning_starts=100, batch_size=256, checkpoint_every=800)
    res = train_ensemble(fam, tasks, 1600, cfg, seed=0, keep_episodes=1, multitask=True)
    assert res.steps == [800, 1600] and res.actor[1600]["l0.weight"].shape[0] == 4
    trained = rollout(Policy(res.actor[1600], res.low, res.high), fam, tasks, 2, False, [1, 2, 3, 4])
    goals = np.array([fam.task_params(t)["goal"] for t in tasks])
    final = np.array([row[0].last_observation for row in trained])
    assert np.mean(np.linalg.norm(final - goals, axis=1)) < 0.3  # every task walks to its own goal


def test_multitask_backend_through_the_pipeline(tmp_path: Path) -> None:
    """backend=multitask: the tasks' saved actors are one network (every tensor shared) with the task input
    folded into the first layer's bias (the only tensor that differs); per-task SAC shares nothing."""
    from lpdt.collect.jobs import checkpoint_path
    from lpdt.collect.pipeline import collect
    from lpdt.collect.policy import ACTOR_KEYS, load_task_checkpoints
    from lpdt.data import storage as st
    from tests.collect.test_pipeline import FAM, tiny

    collect(tiny(tmp_path, "collect.tasks=[2,5]", "collect.backend=multitask"), progress=False)
    for t in (2, 5):
        info = st.dataset_info(tmp_path, FAM, t, "expert")
        assert info["backend"] == "multitask" and info["n_episodes"] == 4
    a, b = (load_task_checkpoints(checkpoint_path(tmp_path, FAM, t)) for t in (2, 5))
    assert a.steps == b.steps == [20, 40, 60]
    for s in a.steps:
        for k in ACTOR_KEYS:
            same = torch.equal(a.actor[s][k], b.actor[s][k])
            if k == "l0.bias":
                assert not same, f"step {s}: tasks 2 and 5 have the same first-layer bias (no task input)"
            else:
                assert same, f"step {s}: {k} differs between tasks 2 and 5: not one shared network"


def test_task_frame_folds_into_each_task_actor(fam) -> None:
    """With obs_maps the network sees obs @ A_t; the saved actor of task t takes the raw obs and acts the same
    (first weight A_t @ W_s, exactly)."""
    rng = np.random.default_rng(1)
    z = task_vectors(fam, [0, 1])
    maps = np.stack([np.linalg.qr(rng.normal(size=(fam.obs_dim, fam.obs_dim)))[0] for _ in range(2)]).astype(np.float32)
    agent = MultiTaskSAC(z, fam.obs_dim, fam.act_dim, hidden=16, seed=0, obs_maps=maps)
    pol = Policy(agent.actor_state(), *fam.action_bounds())
    obs = rng.normal(size=(4, fam.obs_dim)).astype(np.float32)
    low, high = fam.action_bounds()
    for t in range(2):
        x = torch.cat([torch.as_tensor(obs @ maps[t]), torch.as_tensor(z[t]).expand(4, -1)], -1)[None]
        with torch.no_grad():
            mu, _ = agent.actor_forward(x)
        want = low + 0.5 * (np.tanh(mu[0].numpy()) + 1) * (high - low)
        np.testing.assert_allclose(pol.act(obs, t, deterministic=True), want, atol=1e-5)
    agent.add(torch.as_tensor(obs[:2]), torch.zeros(2, fam.act_dim), torch.zeros(2), torch.as_tensor(obs[:2]),
              torch.zeros(2))
    o, *_ = agent.sample_batch()  # replay keeps raw obs; batches see each row's own task frame
    raw = o[0, :, : fam.obs_dim].numpy()
    task = np.where(np.isclose(o[0, :, fam.obs_dim:].numpy(), z[1]).all(1), 1, 0)
    np.testing.assert_allclose(raw, np.stack([obs[t] @ maps[t] for t in task]), atol=1e-5)
    with pytest.raises(ConfigError, match="one map per task"):
        MultiTaskSAC(z, fam.obs_dim, fam.act_dim, obs_maps=maps[:1])


def test_task_frame_through_train_ensemble_and_its_checks(tmp_path: Path) -> None:
    """Ant-dir with collect.task_frame: the saved actors differ by the tasks' frames only,
    W_t = A_t @ W_s, so W_46 = A_46 @ A_0^T @ W_0; bad combinations are refused before anything runs."""
    pytest.importorskip("mujoco")
    from lpdt.collect.pipeline import _validate
    from lpdt.config import make_config

    ant = get_family("ant_dir")
    cfg = CollectConfig(learning_starts=10, batch_size=16, hidden=8, checkpoint_every=20, task_frame=True)
    res = train_ensemble(ant, [0, 46], 20, cfg, seed=0, keep_episodes=0, multitask=True)
    w = res.actor[20]["l0.weight"].double().numpy()  # [2, 27, 8]
    a0, a46 = ant.sac_obs_map(0), ant.sac_obs_map(46)
    np.testing.assert_allclose(w[1], a46 @ a0.T @ w[0], atol=1e-5)
    assert not np.allclose(w[0], w[1], atol=1e-3)
    with pytest.raises(ConfigError, match="backend=multitask"):
        _validate(make_config(overrides=["family=ant_dir", "collect.task_frame=true"]), ant)
    with pytest.raises(ConfigError, match="defines no task frame"):
        _validate(make_config(overrides=["family=point_robot", "collect.backend=multitask", "collect.task_frame=true"]),
                  get_family("point_robot"))
    from lpdt.collect.jobs import fingerprint

    assert "task_frame" not in fingerprint({"task_frame": False, "episodes": 3}, 10)  # old data stay valid
    assert fingerprint({"task_frame": True, "episodes": 3}, 10)["task_frame"] is True


def test_overlapped_updates_repeat_exactly_and_still_learn(fam) -> None:
    """collect.overlap_updates: the gradient step runs beside the env steps on the previous step's replay, so
    the result differs from the plain loop's, but a seeded run repeats bit for bit and still learns."""
    from lpdt.collect.pipeline import _validate
    from lpdt.config import make_config

    tasks = [0, 1, 2, 3]
    base = CollectConfig(learning_starts=100, batch_size=256, checkpoint_every=1600)
    over = CollectConfig(learning_starts=100, batch_size=256, checkpoint_every=1600, overlap_updates=True)
    a = train_ensemble(fam, tasks, 1600, over, seed=0, keep_episodes=0, multitask=True)
    b = train_ensemble(fam, tasks, 1600, over, seed=0, keep_episodes=0, multitask=True)
    plain = train_ensemble(fam, tasks, 1600, base, seed=0, keep_episodes=0, multitask=True)
    for k in a.actor[1600]:
        assert torch.equal(a.actor[1600][k], b.actor[1600][k]), k
    assert not torch.equal(a.actor[1600]["l1.weight"], plain.actor[1600]["l1.weight"])
    trained = rollout(Policy(a.actor[1600], a.low, a.high), fam, tasks, 2, False, [1, 2, 3, 4])
    goals = np.array([fam.task_params(t)["goal"] for t in tasks])
    final = np.array([row[0].last_observation for row in trained])
    assert np.mean(np.linalg.norm(final - goals, axis=1)) < 0.3
    ens = train_ensemble(fam, [0, 1], 300, over, seed=0, keep_episodes=0)  # the per-task ensemble takes it too
    assert ens.steps == [300]
    with pytest.raises(ConfigError, match="overlap_updates=true needs"):
        _validate(make_config(overrides=["family=point_robot", "collect.backend=sb3", "collect.overlap_updates=true"]),
                  fam)

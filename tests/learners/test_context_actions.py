"""CORRO's and CSRO's action units: every network sees [-1, 1], the env its own box (``model.<section>.actions``).

Point-robot's box is ±0.1, so the default ``actions=unit`` must scale the data's, the contexts' and the test
prompts' actions by 10 on the way in and the actor's by 0.1 on the way out; ``actions=env`` (the runs made
before the option) leaves every array in the env's units. On a [-1, 1] box both are the identity.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

import lpdt.train.loop as loop
from lpdt.config import config_from_dict, saved_run_config, to_dict
from lpdt.learners import get_learner
from lpdt.methods.context.common import ActionMap, context_of
from lpdt.runs import config_hash
from tests.learners.test_context_learners import _cfg


def test_action_map_scales_a_point_robot_box_and_passes_a_unit_box_through():
    amap = ActionMap([-0.1, -0.1], [0.1, 0.1])
    a = np.array([[0.1, -0.05], [0.0, 0.02]], np.float32)
    np.testing.assert_allclose(amap.to_net(a), [[1.0, -0.5], [0.0, 0.2]], rtol=1e-6)
    np.testing.assert_allclose(amap.to_env(amap.to_net(a)), a, rtol=1e-6, atol=1e-8)
    assert [b.tolist() for b in amap.net_box] == [[-1, -1], [1, 1]]
    skew = ActionMap([0.0, -2.0], [1.0, 2.0])  # center (0.5, 0), scale (0.5, 2)
    np.testing.assert_allclose(skew.to_net(np.array([1.0, -2.0])), [1.0, -1.0])
    np.testing.assert_allclose(skew.to_env(np.array([-1.0, 0.5])), [0.0, 1.0])
    unit = ActionMap(-np.ones(3), np.ones(3))
    assert unit.identity and unit.to_net(a) is a and unit.to_env(a) is a  # MuJoCo: untouched, bit for bit
    env = ActionMap([-0.1, -0.1], [0.1, 0.1], units="env")
    assert env.identity and env.to_net(a) is a and env.to_env(a) is a
    np.testing.assert_allclose(env.net_box[1], [0.1, 0.1], rtol=1e-6)
    with pytest.raises(Exception, match="unit, env"):
        ActionMap([-1], [1], units="raw")


@pytest.mark.parametrize("variant", ["corro", "csro"])
def test_every_network_sees_unit_actions_and_the_env_gets_its_own(tmp_path, point_data, variant):
    """Default units: the batch's and the contexts' actions are the data's x 10, the actor's box is [-1, 1],
    the test prompt's actions x 10, and the policy sends 0.1 x the actor's action to the env."""
    eps, prompts = point_data
    cfg = _cfg(tmp_path, variant)
    assert getattr(cfg.model, variant).actions == "unit"
    learner = get_learner(cfg)
    sampler, info = loop.make_sampler(cfg)
    table = sampler.table
    for i, t in enumerate(table.tasks):
        raw = np.concatenate([e.actions for e in eps[t]])
        np.testing.assert_allclose(table.data[i]["act"], raw * 10, rtol=1e-5)
    batch = sampler.sample()
    assert 0.5 < np.abs(batch["act"]).max() <= 1 and 0.5 < np.abs(batch["ctx_act"]).max() <= 1
    model = learner.build_model(cfg, info).eval()
    assert model.actor.low.tolist() == [-1, -1] and model.actor.high.tolist() == [1, 1]
    chosen = learner.test_prompts(model, cfg, cfg.eval, None, prompts, [45, 46], np.random.default_rng(0), 0,
                                  None, info, 0.0, torch.device("cpu"), None)
    for t, ctx in chosen.windows.items():
        match = [e for e in prompts[t] if np.allclose(e.observations, ctx["ctx_obs"])]
        assert len(match) == 1
        np.testing.assert_allclose(ctx["ctx_act"], match[0].actions * 10, rtol=1e-5)
    pol = learner.make_policy(model, cfg.model, cfg.eval, list(chosen.windows.values()), None, 1.0, 0.0, 20, 2, "cpu")
    pol.reset(2)
    obs = np.random.default_rng(1).normal(0, 0.5, (2, 2)).astype(np.float32)
    sent = pol.act(obs, 0)
    with torch.no_grad():
        net = model.actor.act(torch.cat([torch.as_tensor(obs), pol.z], -1)).numpy()
    np.testing.assert_allclose(sent, 0.1 * net, rtol=1e-6)
    assert np.abs(sent).max() <= 0.1 + 1e-6


@pytest.mark.parametrize("variant", ["corro", "csro"])
def test_env_units_keep_the_runs_made_before_the_option(tmp_path, point_data, variant):
    """``actions=env``: the data's actions as stored, the actor's box the env's (±0.1), the policy's action the
    actor's; its config hash is the hash of a config without the key (the committed runs keep their names)."""
    eps, _ = point_data
    cfg = _cfg(tmp_path, variant, f"model.{variant}.actions=env")
    sampler, info = loop.make_sampler(cfg)
    t0 = sampler.table.tasks[0]
    np.testing.assert_array_equal(sampler.table.data[0]["act"], np.concatenate([e.actions for e in eps[t0]]))
    model = get_learner(cfg).build_model(cfg, info).eval()
    np.testing.assert_allclose(model.actor.high.numpy(), [0.1, 0.1], rtol=1e-6)
    ctx = [context_of([point_data[1][t][0]]) for t in (45, 46)]
    pol = get_learner(cfg).make_policy(model, cfg.model, cfg.eval, ctx, None, 1.0, 0.0, 20, 2, "cpu")
    pol.reset(2)
    obs = np.zeros((2, 2), np.float32)
    with torch.no_grad():
        net = model.actor.act(torch.cat([torch.as_tensor(obs), pol.z], -1)).numpy()
    np.testing.assert_array_equal(pol.act(obs, 0), net)
    unit = _cfg(tmp_path, variant)
    assert config_hash(cfg) != config_hash(unit)
    d = to_dict(cfg)
    d["model"][variant].pop("actions")
    assert config_hash(config_from_dict(saved_run_config(d))) == config_hash(cfg)

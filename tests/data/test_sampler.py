import numpy as np
import pytest

from lpdt.data.arrays import StateNorm, returns_to_go
from lpdt.methods.dt.sampler import PromptBatchSampler
from tests.conftest import make_episodes


def test_returns_to_go_by_hand():
    r = np.array([1.0, -2.0, 0.5, 3.0], np.float32)
    np.testing.assert_allclose(returns_to_go(r), [2.5, 1.5, 3.5, 3.0])


def _sampler(K=4, Kp=3, T=9, second=False, norm=None, tasks=(2, 5, 7), bpt=16):
    eps = make_episodes(tasks, n_eps=3, T=T)
    prompts = make_episodes(tasks, n_eps=2, T=T, seed=1)
    # identity normalisation keeps the encoded step ids readable
    norm = norm or StateNorm(np.zeros(5, np.float32), np.ones(5, np.float32))
    s = PromptBatchSampler(eps, prompts, list(tasks), context_len=K, prompt_len=Kp, batch_per_task=bpt,
                           rtg_scale=2.0, norm=norm, second_prompt=second, seed=3)
    return s, eps, prompts


def test_shapes_and_dtypes():
    s, _, _ = _sampler(second=True)
    b = s.sample()
    B = 3 * 16
    assert b["states"].shape == (B, 4, 5) and b["actions"].shape == (B, 4, 3)
    assert b["rtg"].shape == (B, 4, 1) and b["timesteps"].shape == (B, 4) and b["mask"].shape == (B, 4)
    assert b["prompt_states"].shape == (B, 3, 5) and b["prompt2_mask"].shape == (B, 3)
    assert b["task_index"].tolist() == [0] * 16 + [1] * 16 + [2] * 16
    t = s.sample_torch()
    assert t["timesteps"].dtype.is_floating_point is False and t["states"].dtype.is_floating_point


def test_windows_left_padded_consecutive_and_rtg_matches_hand_computation():
    s, eps, _ = _sampler(K=4, T=9, bpt=64)
    b = s.sample()
    tasks = s.tasks
    saw_padding = False
    for i in range(len(b["mask"])):
        m = b["mask"][i].astype(bool)
        n = m.sum()
        assert n >= 1 and m[-n:].all() and not m[: len(m) - n].any(), "real steps must sit at the right end"
        saw_padding |= n < len(m)
        assert np.all(b["states"][i][~m] == 0) and np.all(b["actions"][i][~m] == 0) and np.all(b["rtg"][i][~m] == 0)
        code = b["states"][i][m, 0].astype(int)
        task, ep, steps = code // 1000, (code % 1000) // 100, code % 100
        assert (task == tasks[b["task_index"][i]]).all(), "sequence must come from its labelled task"
        assert len(set(ep)) == 1 and np.all(np.diff(steps) == 1), "one episode, consecutive steps"
        np.testing.assert_array_equal(b["timesteps"][i][m], steps)
        e = eps[task[0]][ep[0]]
        np.testing.assert_allclose(b["rtg"][i][m, 0], returns_to_go(e.rewards)[steps] / 2.0, rtol=1e-6)
        np.testing.assert_allclose(b["actions"][i][m], e.actions[steps])
    assert saw_padding, "windows near an episode's end must be padded"


def test_prompts_come_from_the_same_task_and_the_prompt_set():
    s, _, prompts = _sampler(second=True)
    b = s.sample()
    for key in ("prompt_", "prompt2_"):
        for i in range(len(b["task_index"])):
            m = b[f"{key}mask"][i].astype(bool)
            code = b[f"{key}states"][i][m, 0].astype(int)
            assert (code // 1000 == s.tasks[b["task_index"][i]]).all()
            ep = (code % 1000) // 100
            assert ep.max() < len(prompts[s.tasks[0]])  # prompt episodes, not training ones
            assert m.all(), "a prompt window lies inside its episode when the episode is long enough"


def test_two_prompts_are_drawn_independently():
    s, _, _ = _sampler(second=True, T=30, bpt=32)
    b = s.sample()
    assert not np.array_equal(b["prompt_states"], b["prompt2_states"])


def test_normalisation_uses_training_tasks_only():
    eps = make_episodes([0, 1, 9], n_eps=2, T=6)
    eps[9][0].observations[:] += 1e4  # a "test task" with wild states
    prompts = make_episodes([0, 1], n_eps=1, T=6)
    s = PromptBatchSampler(eps, prompts, [0, 1], context_len=3, prompt_len=2, batch_per_task=2, rtg_scale=1.0)
    train_obs = np.concatenate([e.observations for t in (0, 1) for e in eps[t]])
    np.testing.assert_allclose(s.norm.mean, train_obs.mean(0), rtol=1e-5)
    np.testing.assert_allclose(s.norm.std, train_obs.std(0) + 1e-6, rtol=1e-5)


def test_same_seed_same_batches():
    a, _, _ = _sampler()
    b, _, _ = _sampler()
    for _ in range(3):
        x, y = a.sample(), b.sample()
        for k in x:
            np.testing.assert_array_equal(x[k], y[k])


def test_missing_task_is_a_clear_error():
    eps = make_episodes([0], n_eps=1, T=5)
    with pytest.raises(Exception, match="no episodes for task 1"):
        PromptBatchSampler(eps, eps, [0, 1], context_len=3, prompt_len=2, batch_per_task=1, rtg_scale=1.0)


def _form_sampler(rtg, window, T=9, Kp=3):
    eps = make_episodes((2, 5), n_eps=3, T=T)
    prompts = make_episodes((2, 5), n_eps=2, T=T, seed=1)
    norm = StateNorm(np.zeros(5, np.float32), np.ones(5, np.float32))
    s = PromptBatchSampler(eps, prompts, [2, 5], context_len=4, prompt_len=Kp, batch_per_task=64, rtg_scale=2.0,
                           norm=norm, prompt_rtg=rtg, prompt_window=window, seed=4)
    return s, prompts


@pytest.mark.parametrize("window", ["random", "end"])
def test_window_return_to_go_is_the_sum_of_the_windows_own_rewards(window):
    """panxulab/LPDT's prompt: R at a prompt step = the rewards from it to the window's last step only."""
    s, prompts = _form_sampler("window", window)
    b = s.sample()
    for i in range(len(b["task_index"])):
        code = b["prompt_states"][i][:, 0].astype(int)
        task, ep, steps = code // 1000, (code % 1000) // 100, code % 100
        r = prompts[task[0]][ep[0]].rewards[steps]  # the window's rewards [K*]
        np.testing.assert_allclose(b["prompt_rtg"][i][:, 0] * 2.0, np.cumsum(r[::-1])[::-1], rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(b["prompt_rtg"][i][-1, 0] * 2.0, r[-1], rtol=1e-5)  # last step: its own reward


def test_episode_return_to_go_and_prompt_dts_window_before_the_last_step():
    """mxu34/prompt-dt's prompt: the K* steps from T - K* - 1 (not the last one), the episode's R."""
    s, prompts = _form_sampler("episode", "end", T=9, Kp=3)
    b = s.sample()
    for i in range(len(b["task_index"])):
        code = b["prompt_states"][i][:, 0].astype(int)
        task, ep, steps = code // 1000, (code % 1000) // 100, code % 100
        np.testing.assert_array_equal(steps, [5, 6, 7])  # 9 - 3 - 1 = 5
        e = prompts[task[0]][ep[0]]
        np.testing.assert_allclose(b["prompt_rtg"][i][:, 0] * 2.0, returns_to_go(e.rewards)[steps], rtol=1e-5)
        assert not np.allclose(returns_to_go(e.rewards)[steps], returns_to_go(e.rewards[steps]))


def test_evaluation_prompts_are_drawn_as_the_sampler_draws_them():
    """The test-time prompt (``eval.rollout.prompt_window``) has the training sampler's form."""
    from lpdt.methods.dt.policy import prompt_window

    ep = make_episodes((3,), n_eps=1, T=12)[3][0]
    rng = np.random.default_rng(0)
    for _ in range(20):
        w = prompt_window(ep, 4, rng, rtg="window", window="random")
        steps = w["states"][:, 0].astype(int) % 100
        np.testing.assert_allclose(w["rtg"], np.cumsum(ep.rewards[steps][::-1])[::-1], rtol=1e-5, atol=1e-6)
        np.testing.assert_array_equal(w["timesteps"], steps)
    w = prompt_window(ep, 4, rng, rtg="episode", window="end")
    np.testing.assert_array_equal(w["timesteps"], [7, 8, 9, 10])
    np.testing.assert_allclose(w["rtg"], returns_to_go(ep.rewards)[7:11], rtol=1e-6)
    short = make_episodes((3,), n_eps=1, T=2)[3][0]  # shorter than K*: left-padded, whole episode
    w = prompt_window(short, 4, rng, rtg="window", window="end")
    np.testing.assert_array_equal(w["mask"], [0, 0, 1, 1])
    np.testing.assert_allclose(w["rtg"][2:], returns_to_go(short.rewards), rtol=1e-6)

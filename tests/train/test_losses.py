import math

import torch

from lpdt.config import ModelConfig
from lpdt.methods.dt.losses import masked_action_mse, total_loss
from lpdt.methods.dt.regularizers import classifier_loss, infonce_loss


def test_masked_action_mse_by_hand():
    pred = torch.tensor([[[1.0, 2.0], [0.0, 0.0]], [[3.0, -1.0], [5.0, 5.0]]])
    target = torch.tensor([[[0.0, 0.0], [9.0, 9.0]], [[1.0, 1.0], [4.0, 5.0]]])
    mask = torch.tensor([[1, 0], [1, 1]])
    # real steps: (1,2)-(0,0): 1+4; (3,-1)-(1,1): 4+4; (5,5)-(4,5): 1 -> 14 over 3 steps * 2 dims
    assert math.isclose(float(masked_action_mse(pred, target, mask)), 14 / 6, rel_tol=1e-6)


def test_classifier_loss_by_hand():
    logits = torch.tensor([[2.0, 0.0, -1.0], [0.5, 0.5, 3.0]])
    y = torch.tensor([0, 1])
    lse = [math.log(math.exp(2) + 1 + math.exp(-1)), math.log(2 * math.exp(0.5) + math.exp(3))]
    expected = ((lse[0] - 2.0) + (lse[1] - 0.5)) / 2
    assert math.isclose(float(classifier_loss(logits, y)), expected, rel_tol=1e-6)


def test_infonce_by_hand_with_same_task_entries_excluded():
    # unit vectors make cosine similarity a plain dot product
    z = torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
    zp = torch.tensor([[0.6, 0.8], [0.0, 1.0], [-1.0, 0.0]])
    tasks = torch.tensor([0, 1, 0])
    tau = 0.5
    sim = z @ zp.T / tau
    # sample 0: positive zp0, negative zp1 (task 1); zp2 is the same task -> excluded
    l0 = -sim[0, 0] + torch.logsumexp(torch.stack([sim[0, 0], sim[0, 1]]), 0)
    # sample 1: positive zp1, negatives zp0 and zp2
    l1 = -sim[1, 1] + torch.logsumexp(sim[1], 0)
    # sample 2: positive zp2, negative zp1; zp0 excluded
    l2 = -sim[2, 2] + torch.logsumexp(torch.stack([sim[2, 2], sim[2, 1]]), 0)
    expected = (l0 + l1 + l2) / 3
    torch.testing.assert_close(infonce_loss(z * 3, zp, tasks, tau, "all"), expected)  # scale-invariant (cosine)


def test_infonce_is_low_for_separated_tasks_and_high_for_collapsed():
    tasks = torch.arange(4)
    e = torch.eye(4)
    for pairs in ("per_task", "all"):  # one row per task: both forms agree
        good = infonce_loss(e, e, tasks, 0.1, pairs)
        bad = infonce_loss(torch.ones(4, 4), torch.ones(4, 4), tasks, 0.1, pairs)
        assert good < 0.01 and math.isclose(float(bad), math.log(4), rel_tol=1e-5)


def test_infonce_floor_with_two_tasks_of_eight_is_the_value_the_cheetah_dir_runs_log():
    """Cosine similarity bounds the logits to [-1/τ, 1/τ], so with N negatives the loss cannot go below
    ln(1 + N e^(-2/τ)). Cheetah-dir at τ = 1, 2 tasks × 8 sequences: each prompt has 8 negatives (its 7
    same-task neighbours are masked out), floor ln(1 + 8 e^-2) = 0.7337, what every run logs from step
    ~500 (docs/results.md). Counting the neighbours as negatives would raise it to ln(1 + 7 + 8 e^-2)."""
    tasks = torch.tensor([0] * 8 + [1] * 8)
    z = torch.tensor([[1.0, 0.0]] * 8 + [[-1.0, 0.0]] * 8)  # the two tasks at opposite poles
    loss = infonce_loss(z, z.clone(), tasks, 1.0, "all")
    assert math.isclose(float(loss), math.log(1 + 8 * math.exp(-2)), rel_tol=1e-6)
    assert math.isclose(float(loss), 0.7337, abs_tol=1e-4)
    assert math.isclose(float(infonce_loss(z, z.clone(), tasks, 0.5, "all")), math.log(1 + 8 * math.exp(-4)),
                        rel_tol=1e-5)


def test_infonce_per_task_at_perfect_separation_of_two_tasks():
    """panxulab/LPDT's form (one query and one key per task, the other task's key the only negative) on
    two perfectly separated tasks: ln(1 + e^(-2/τ)), ≈ 0 at its τ = 0.1 (the ``info_nce`` default it runs)
    and 0.127 at the paper's table's τ = 1, against today's all-pairs floor of 0.7337 at τ = 1."""
    tasks = torch.tensor([0] * 8 + [1] * 8)
    z = torch.tensor([[1.0, 0.0]] * 8 + [[-1.0, 0.0]] * 8)
    assert float(infonce_loss(z, z.clone(), tasks, 0.1)) < 1e-8  # default pairs: per_task
    assert math.isclose(float(infonce_loss(z, z.clone(), tasks, 1.0, "per_task")), math.log(1 + math.exp(-2)),
                        rel_tol=1e-6)
    assert math.isclose(math.log(1 + math.exp(-2)), 0.1269, abs_tol=1e-4)
    assert math.isclose(float(ModelConfig().infonce_temperature), 0.1) and ModelConfig().infonce_pairs == "per_task"


def test_infonce_per_task_reads_only_each_tasks_first_row_by_hand():
    """One query (the first row's z) and one key (that row's z_pos) per task, in order of first appearance;
    the other rows are not read, whatever they hold."""
    tasks = torch.tensor([1, 1, 0, 0, 1])
    z = torch.tensor([[1.0, 0.0], [5.0, 5.0], [0.0, 1.0], [-3.0, 2.0], [7.0, -1.0]])
    zp = torch.tensor([[0.6, 0.8], [1.0, 1.0], [-0.8, 0.6], [2.0, 0.0], [0.0, -1.0]])
    tau = 0.5
    q, k = z[[0, 2]], zp[[0, 2]]  # task 1's row 0, task 0's row 2 (all unit vectors)
    sim = q @ k.T / tau  # [2, 2]
    expected = (torch.logsumexp(sim, 1) - sim.diag()).mean()
    torch.testing.assert_close(infonce_loss(z, zp, tasks, tau, "per_task"), expected)
    z2, zp2 = z.clone(), zp.clone()
    z2[[1, 3, 4]] = torch.randn(3, 2)
    zp2[[1, 3, 4]] = torch.randn(3, 2)
    torch.testing.assert_close(infonce_loss(z2, zp2, tasks, tau, "per_task"), expected)
    assert not torch.allclose(infonce_loss(z2, zp2, tasks, tau, "all"), infonce_loss(z, zp, tasks, tau, "all"))


def test_total_loss_adds_lambda_times_regulariser():
    out = {"action": torch.zeros(2, 1, 1), "task_logits": torch.tensor([[0.0, 0.0], [0.0, 0.0]])}
    batch = {"actions": torch.ones(2, 1, 1), "mask": torch.ones(2, 1), "task_index": torch.tensor([0, 1])}
    loss, parts = total_loss(out, batch, ModelConfig(reg="classifier", reg_weight=0.1))
    assert math.isclose(float(loss), 1.0 + 0.1 * math.log(2), rel_tol=1e-6)
    assert math.isclose(parts["classifier_loss"], math.log(2), rel_tol=1e-6)
    loss, parts = total_loss(out, batch, ModelConfig(reg="none"))
    assert float(loss) == 1.0 and "classifier_loss" not in parts


def test_total_loss_passes_the_configs_infonce_pairs_and_temperature():
    """``model.infonce_pairs`` and ``model.infonce_temperature`` reach the loss: ``all`` and ``per_task`` differ on
    these rows, and each equals infonce_loss called with that mode (a resumed older run may carry ``all``)."""
    tasks = torch.tensor([1, 1, 0, 0, 1])
    z = torch.tensor([[1.0, 0.0], [5.0, 5.0], [0.0, 1.0], [-3.0, 2.0], [7.0, -1.0]])
    zp = torch.tensor([[0.6, 0.8], [1.0, 1.0], [-0.8, 0.6], [2.0, 0.0], [0.0, -1.0]])
    out = {"action": torch.zeros(5, 1, 1), "z": z, "z_pos": zp}
    batch = {"actions": torch.zeros(5, 1, 1), "mask": torch.ones(5, 1), "task_index": tasks}
    got = {}
    for pairs in ("per_task", "all"):
        for tau in (0.1, 0.7):
            _, parts = total_loss(out, batch, ModelConfig(reg="infonce", infonce_pairs=pairs,
                                                          infonce_temperature=tau))
            got[pairs, tau] = parts["infonce_loss"]
            assert math.isclose(got[pairs, tau], float(infonce_loss(z, zp, tasks, tau, pairs)), rel_tol=1e-6)
    assert len({round(v, 6) for v in got.values()}) == 4

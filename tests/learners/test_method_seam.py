"""The promise of the method seam: a method is one package, the harness knows none by name, no import cycle.

- a method family defined in ``tests/`` alone (``toy_method.py``: its options section, rule, named method,
  stage, learner) trains, resumes and evaluates through the CLI, and shows in ``lpdt config``, without a line
  of ``src/`` changed;
- no module outside ``lpdt/methods/`` compares ``model.variant`` with a method's name;
- the graph of lpdt's packages (top-level modules and subpackages; each method family its own node) has no
  cycle, counting imports inside functions too. Imports under ``if TYPE_CHECKING:`` are left out: they never
  run (annotations only).
"""

from __future__ import annotations

import ast
import json
from pathlib import Path

import pytest

from lpdt import registry
from lpdt.cli import main
from lpdt.config import make_config, to_dict
from lpdt.errors import ConfigError
from lpdt.runs import config_hash
from tests.learners import toy_method

SRC = Path(__file__).resolve().parents[2] / "src" / "lpdt"


@pytest.fixture
def toy():
    toy_method.register()
    yield toy_method
    toy_method.unregister()


def test_a_method_from_tests_alone_trains_resumes_and_evaluates_through_the_cli(tmp_path, toy, point_data, capsys):
    runs = f"runs_dir={tmp_path}/runs"
    (tmp_path / "data" / "point_robot").mkdir(parents=True)  # the data themselves: point_data, in memory
    common = [runs, f"data_dir={tmp_path}/data", "model.variant=toy", "model.toy.hidden=6", "train.steps=4",
              "train.log_every=1", "train.ckpt_every=2", "train.lr=0.01", "eval.episodes=2", "eval.seeds=[0]"]
    assert main(["train", "name=toy_s0", *common]) == 0
    run = tmp_path / "runs" / "toy_s0"
    saved = (run / "config.yaml").read_text()
    assert "toy:\n    hidden: 6\n    stage_steps: 3\n    mode: mean\n" in saved  # its own section, in the run
    recs = [json.loads(ln) for ln in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["stage_step"] for r in recs if "toy_stage_loss" in r] == [1, 2, 3]  # the shared stage runner
    assert [r["step"] for r in recs if "loss" in r] == [1, 2, 3, 4]
    assert main(["train", "--resume", str(run), "train.steps=6"]) == 0
    resumed = [json.loads(ln) for ln in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in resumed if "loss" in r] == [1, 2, 3, 4, 5, 6]
    assert main(["train", "name=toy_full", *common[:4], *common[5:], "train.steps=6"]) == 0  # uninterrupted
    full = [json.loads(ln) for ln in (tmp_path / "runs" / "toy_full" / "metrics.jsonl").read_text().splitlines()]
    assert [r["loss"] for r in resumed if "loss" in r] == [r["loss"] for r in full if "loss" in r]
    assert main(["eval", str(run)]) == 0
    res = json.loads((run / "eval" / "last.json").read_text())
    assert res["variant"] == "toy" and res["toy_mode"] == "mean" and res["tasks"] == [45, 46, 47, 48, 49]
    capsys.readouterr()
    assert main(["config", "--fields"]) == 0
    assert "model.toy.stage_steps" in capsys.readouterr().out


def test_a_registered_method_gets_checked_options_a_rule_and_a_named_method(toy):
    from lpdt.methods import METHODS, method_overrides

    with pytest.raises(ConfigError, match="model.toy.mode: 'max' is not one of mean, last"):
        make_config(overrides=["model.variant=toy", "model.toy.mode=max"])
    with pytest.raises(ConfigError, match="model.toy.hidden=0 is out of range"):
        make_config(overrides=["model.toy.hidden=0"])
    with pytest.raises(ConfigError, match="no prompt to regularise"):
        make_config(overrides=["model.variant=toy", "model.reg=classifier"])
    assert method_overrides("toy-bc") == ["model.variant=toy", "model.reg=none"] and "toy-bc" in METHODS
    # another method's section shapes nothing a run does: adding one renames no run
    cfg = make_config(overrides=["model.reg=classifier"])
    with_toy = config_hash(cfg)
    assert "toy" in to_dict(cfg)["model"]
    toy.unregister()
    assert "toy" not in to_dict(make_config(overrides=["model.reg=classifier"]))["model"]
    assert config_hash(make_config(overrides=["model.reg=classifier"])) == with_toy
    toy.register()


def test_an_unregistered_options_section_is_an_unknown_key():
    with pytest.raises(ConfigError, match="unknown config key 'model.toy'"):
        make_config(overrides=["model.toy.hidden=3"])


def _modules() -> list[tuple[str, Path]]:
    out = []
    for p in sorted(SRC.rglob("*.py")):
        parts = p.relative_to(SRC).with_suffix("").parts
        out.append((".".join(("lpdt", *parts)).removesuffix(".__init__"), p))
    return out


def _node(module: str) -> str:
    """A module's node: ``lpdt.methods.<family>`` for a method family, else its top-level module or package."""
    parts = module.split(".")
    if len(parts) >= 3 and parts[1] == "methods":
        return ".".join(parts[:3])
    return ".".join(parts[:2])


def _imports(tree: ast.AST):
    """Every lpdt import of a module, nested ones included, but not those under ``if TYPE_CHECKING:``."""
    def visit(node: ast.AST):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                yield from (x for n in child.orelse for x in visit_one(n))
                continue
            yield from visit_one(child)

    def visit_one(node: ast.AST):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module and node.module.startswith("lpdt"):
            if node.module == "lpdt":
                yield from (f"lpdt.{a.name}" for a in node.names)
            else:
                yield node.module
        elif isinstance(node, ast.Import):
            yield from (a.name for a in node.names if a.name.startswith("lpdt."))
        yield from visit(node)

    yield from visit(tree)


def test_the_package_import_graph_has_no_cycle():
    edges: dict[str, set[str]] = {}
    for module, path in _modules():
        src = _node(module)
        for target in _imports(ast.parse(path.read_text())):
            dst = _node(target)
            if dst not in (src, "lpdt"):
                edges.setdefault(src, set()).add(dst)
    # depth-first search for a back edge; report the cycle
    state: dict[str, int] = {}
    stack: list[str] = []

    def dfs(v: str) -> list[str] | None:
        state[v] = 1
        stack.append(v)
        for w in sorted(edges.get(v, ())):
            if state.get(w) == 1:
                return [*stack[stack.index(w):], w]
            if w not in state and (cycle := dfs(w)):
                return cycle
        state[v] = 2
        stack.pop()
        return None

    for v in sorted(edges):
        if v not in state:
            cycle = dfs(v)
            assert cycle is None, "import cycle: " + " -> ".join(cycle)
    assert "lpdt.methods.dt" in edges["lpdt.methods.metadt"]  # the graph is read (Meta-DT builds on the DT family)


def _compares_variant_with_a_name(tree: ast.AST, names: set[str]) -> list[int]:
    def is_variant(n: ast.AST) -> bool:
        return (isinstance(n, ast.Attribute) and n.attr == "variant") or (isinstance(n, ast.Name) and n.id == "variant")

    def literals(n: ast.AST) -> set[str]:
        if isinstance(n, ast.Constant) and isinstance(n.value, str):
            return {n.value}
        if isinstance(n, (ast.Tuple, ast.List, ast.Set)):
            return {e.value for e in n.elts if isinstance(e, ast.Constant) and isinstance(e.value, str)}
        return set()

    hits = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            operands = [node.left, *node.comparators]
            if any(is_variant(o) for o in operands) and any(literals(o) & names for o in operands):
                hits.append(node.lineno)
    return hits


def test_no_module_outside_the_method_packages_compares_the_variant():
    names = set(registry.variants())
    bad = []
    for module, path in _modules():
        if module.startswith("lpdt.methods."):
            continue
        bad += [f"{path.relative_to(SRC)}:{line}" for line in _compares_variant_with_a_name(ast.parse(path.read_text()),
                                                                                         names)]
    assert not bad, f"model.variant compared with a method's name outside lpdt/methods/: {bad}"
    # the check itself sees such a comparison
    assert _compares_variant_with_a_name(ast.parse("if cfg.model.variant in ('metadt', 'x'): pass"), names) == [1]

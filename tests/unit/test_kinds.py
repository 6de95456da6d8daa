"""Each algorithm, sampler, replay kind and explorer is declared once (issue 44): nothing
outside the declarations compares a run's kind with a name, and an unknown name is one line
naming the known ones, never a fallback."""

import ast
from pathlib import Path

import pytest

from ermrl.algos import ALGOS
from ermrl.core.config import RunConfig
from ermrl.core.errors import ConfigError
from ermrl.explore import EXPLORERS, explorer_spec
from ermrl.replay import REPLAYS, SAMPLERS, replay_spec, sampler_spec
from ermrl.training import kinds

SRC = Path(__file__).parents[2] / "src" / "ermrl"
NAMES = set(ALGOS) | set(REPLAYS) | set(SAMPLERS) | set(EXPLORERS)
# where a name may be compared: the declarations themselves, and the TD loss's own vocabulary
# ('mse', 'huber', 'pal': PAL's loss shares its replay's name)
DECLARATIONS = {"replay/kinds.py", "explore/__init__.py", "algos/common.py"}


def _strings(node: ast.AST) -> set[str]:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return {node.value}
    if isinstance(node, ast.Tuple | ast.List | ast.Set):
        return set().union(*(_strings(e) for e in node.elts))
    return set()


def _dispatches(path: Path, root: Path = SRC) -> list[str]:
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Compare):
            named = _strings(node.left).union(*(_strings(c) for c in node.comparators)) & NAMES
            if named:
                found.append(f"{path.relative_to(root)}:{node.lineno}: {ast.unparse(node)}")
    return found


def test_no_dispatch_on_a_kind_name_outside_the_declarations():
    found = [f for p in sorted(SRC.rglob("*.py")) if str(p.relative_to(SRC)) not in DECLARATIONS
             for f in _dispatches(p)]
    assert not found, "compared with a kind's name outside its declaration:\n" + "\n".join(found)


def test_the_scan_sees_a_dispatch(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("if cfg.replay == 'erm' or algo in ('td3', 'sac') or x == 'other':\n    pass\n")
    assert len(_dispatches(probe, tmp_path)) == 2


@pytest.mark.parametrize("look, name, says", [
    (kinds.algo, "tdd3", "the algorithms are ddpg, td3, sac"),
    (replay_spec, "prioritised", "the replays are uniform, linear, per"),
    (sampler_spec, "triangle", "the samplers are uniform, linear, per, lap"),
    (explorer_spec, "ou", "the explorers are gaussian, an2n"),
])
def test_an_unknown_name_is_one_line_naming_the_known_ones(look, name, says):
    with pytest.raises(ConfigError, match=says):
        look(name)


@pytest.mark.parametrize("replay", list(REPLAYS))
def test_every_replay_kind_declares_what_a_run_reads(replay):
    """Its groups are settings groups RunConfig has, its loss one the learners know."""
    from ermrl.core.config import SETTINGS_GROUPS

    explore = "an2n" if replay == "erm" else "gaussian"
    cfg = RunConfig(algo="td3", replay=replay, explore=explore)
    kinds.validate(cfg)
    assert kinds.groups_read(cfg) <= set(SETTINGS_GROUPS)
    assert kinds.td_loss(cfg) in ("mse", "huber", "pal")


def test_each_sb3_buffer_serves_a_declared_replay_kind():
    pytest.importorskip("stable_baselines3")
    from ermrl.sb3 import BUFFERS

    # six classes, one kind each: a kind named twice would drop a class from the mapping
    assert set(BUFFERS) <= set(REPLAYS) and len(BUFFERS) == 6
    assert all(b.kind == kind for kind, b in BUFFERS.items())

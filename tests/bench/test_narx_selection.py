"""bench/narx_selection.py: the pick rule, seeds disjoint from everything reported, and a
selection run that never touches the manoeuvres."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent.parent
BENCH = ROOT / "bench"


@pytest.fixture(scope="module")
def sel():
    # bench scripts are standalone (not a package): imported as their own directory would
    sys.path.insert(0, str(BENCH))
    try:
        import narx_selection
        yield narx_selection
    finally:
        sys.path.remove(str(BENCH))


def _cand(mean: float, cost: int, tag: str) -> dict:
    return {"mean_nrmse_pct": mean, "cost": cost, "params": {"tag": tag}}


def test_pick_takes_the_lowest_validation_error(sel) -> None:
    scored = [_cand(2.5, 1, "a"), _cand(1.2, 9, "b"), _cand(1.9, 3, "c")]
    assert sel.pick(scored)["params"]["tag"] == "b"


def test_pick_breaks_a_tie_by_cost_and_skips_non_finite(sel) -> None:
    scored = [_cand(1.205, 9, "big"), _cand(1.2, 9, "same"), _cand(1.209, 3, "small"),
              _cand(math.nan, 1, "diverged")]
    assert sel.pick(scored)["params"]["tag"] == "small"
    with pytest.raises(ValueError, match="finite"):
        sel.pick([_cand(math.nan, 1, "x")])


def test_grids_are_ordered_by_cost_and_hold_the_defaults(sel) -> None:
    from models.rom.narx import NarxFFNN, NarxPCE

    grids = sel.candidates()
    assert set(grids) == {"narx-pce", "narx-ffnn", "blackbox-narx-pce", "blackbox-narx-ffnn"}
    assert {"degree": NarxPCE().degree} in [c["params"] for c in grids["narx-pce"]]
    ffnn = NarxFFNN()
    assert {"hidden": ffnn.hidden, "max_iter": ffnn.max_iter} in [
        c["params"] for c in grids["narx-ffnn"]]
    for cands in grids.values():
        costs = [c["cost"] for c in cands]
        assert costs == sorted(costs)


def test_committed_selection_is_the_pick_and_the_grey_box_defaults(sel) -> None:
    from models.rom.narx import NarxFFNN, NarxPCE

    doc = json.loads((BENCH / "results" / "narx_selection.json").read_text())
    assert {"git_commit", "git_dirty"} <= set(doc["meta"])
    families = doc["results"]["families"]
    for family, result in families.items():
        assert sel.pick(result["candidates"])["params"] == result["selected"], family
        assert set(result["candidates"][0]["nrmse_pct"]["front"]) == {
            str(s) for s in sel.VALIDATION_SEEDS}
    # the shipped defaults (what hil rom build trains) are the held-out choice
    for family, cls in (("narx-pce", NarxPCE), ("narx-ffnn", NarxFFNN)):
        chosen = families[family]["selected"]
        assert {k: v for k, v in cls().get_params().items() if k in chosen} == chosen


def test_validation_seeds_are_disjoint_from_training_and_every_test(sel) -> None:
    import narx_accuracy

    from hil.offline.roms import CONVERGENCE_TEST_SEED, DYNAMIC_DESIGN_S, DYNAMIC_TEST_S

    # hil rom build tests a design of seed s on seed s + 1000
    reported = {sel.TRAIN_SEED, sel.TRAIN_SEED + 1000, narx_accuracy.DESIGN_TEST_SEED,
                CONVERGENCE_TEST_SEED, narx_accuracy.UNSEEN_SEED}
    assert set(sel.VALIDATION_SEEDS).isdisjoint(reported)
    assert narx_accuracy.TRAIN_SEED == sel.TRAIN_SEED
    assert narx_accuracy.DESIGN_S == sel.DESIGN_S == DYNAMIC_DESIGN_S
    assert narx_accuracy.DESIGN_TEST_S == DYNAMIC_TEST_S


def test_scoring_never_loads_a_scenario() -> None:
    # a fresh interpreter: the scoring path must not import the manoeuvres or the coupled model
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(BENCH)!r})
        import narx_selection as s
        from models.rom.dynamic_design import build_dynamic_design
        designs = {{b: build_dynamic_design(b, 3.0, 7) for b in s.BRAKES}}
        val = {{b: {{11: build_dynamic_design(b, 1.0, 11)}} for b in s.BRAKES}}
        for fam, params in (("narx-pce", {{"degree": 2}}), ("blackbox-narx-pce", {{"degree": 1}})):
            out = s.score(fam, params, designs, val, lambda m: None)
            assert set(out["nrmse_pct"]) == set(s.BRAKES), out
        bad = [m for m in ("models.scenario", "models.hybrid") if m in sys.modules]
        assert not bad, bad
    """)
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]

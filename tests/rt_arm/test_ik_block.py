"""rt_arm.ik_block: one reseed per episode of IK refusals, then C = 0 (ik_blocked) until the IK answers again."""

import pytest

from rt_arm.ik_block import BLOCKED_AFTER_S, RESEED_AFTER_S, IkBlock

DT = 1.0 / 65.0


def run(block: IkBlock, refused: list[bool]):
    return [block.update(r, DT) for r in refused]


def test_reseeds_once_then_blocks_and_never_storms():
    b = IkBlock()
    n = int(30.0 / DT)  # half a minute of refusals
    vs = run(b, [True] * n)
    reseeds = [i for i, v in enumerate(vs) if v.reseed]
    entered = [i for i, v in enumerate(vs) if v.entered]
    assert len(reseeds) == 1 and len(entered) == 1
    assert reseeds[0] * DT == pytest.approx(RESEED_AFTER_S, abs=DT)
    assert entered[0] * DT == pytest.approx(BLOCKED_AFTER_S, abs=DT)
    assert not any(v.blocked for v in vs[: entered[0]]) and all(v.blocked for v in vs[entered[0]:])


def test_one_success_ends_the_episode_and_the_next_one_has_its_own_reseed():
    b = IkBlock()
    run(b, [True] * 60)
    assert b.blocked
    v = b.update(False, DT)
    assert v == (False, False, False) and not b.blocked and b.t_refused == 0.0
    vs = run(b, [True] * 60)
    assert sum(v.reseed for v in vs) == 1 and sum(v.entered for v in vs) == 1


def test_short_refusals_neither_reseed_nor_block():
    b = IkBlock()
    pattern = ([True] * int(RESEED_AFTER_S / DT - 2) + [False]) * 50
    assert not any(v.reseed or v.blocked for v in run(b, pattern))


def test_bad_bounds_are_refused():
    with pytest.raises(ValueError, match="reseed_after <= blocked_after"):
        IkBlock(0.5, 0.2)
    with pytest.raises(ValueError):
        IkBlock(0.0, 0.2)

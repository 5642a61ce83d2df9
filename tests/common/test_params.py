import dataclasses
import math

import pytest

from common.errors import ParamError
from common.params import ArmParams, BaseParams, PaperParams, Params, PlantParams, Rates, Safety


def test_defaults_are_the_papers_values():
    P = PaperParams()
    assert (P.R_min, P.R_LA, P.R_LG, P.R_UG, P.R_UA, P.R_max) == (0.40, 0.48, 0.56, 0.64, 0.72, 0.80)
    assert (P.V_max, P.gamma, P.R_L, P.R_U) == (0.2, 0.05, 0.3, 0.6)
    R = Rates()
    assert (R.pid_hz, R.cart_hz, R.odom_hz, R.base_hz) == (1000.0, 65.0, 5.0, 2.0)


def test_height_restriction_is_031_m():
    assert PaperParams().z_max == pytest.approx(math.sqrt(0.64**2 - 0.56**2))
    assert round(PaperParams().z_max, 2) == 0.31


def test_params_are_immutable():
    with pytest.raises(dataclasses.FrozenInstanceError):
        PaperParams().R_min = 0.1  # type: ignore[misc]


@pytest.mark.parametrize("kw, words", [
    ({"R_min": 0.5}, "R_min < R_LA < R_LG"),
    ({"R_LA": 0.6}, "R_min < R_LA < R_LG"),
    ({"R_UA": 0.9}, "R_UG < R_UA < R_max"),
    ({"R_LG": 0.62, "R_UG": 0.61}, None),
    ({"R_L": 0.7}, "R_L < R_U"),
    ({"gamma": 1.5}, "gamma"),
    ({"V_max": -1.0}, "V_max"),
    ({"V_max": float("nan")}, "V_max"),
    ({"v_ref": 0.3}, "v_ref < V_max"),
])
def test_paper_params_rules(kw, words):
    with pytest.raises(ParamError) as e:
        PaperParams(**kw)
    if words:
        assert words in str(e.value)


def test_rates_must_be_positive():
    with pytest.raises(ParamError, match="pid_hz"):
        Rates(pid_hz=0.0)
    with pytest.raises(ParamError, match="plant_substeps"):
        Rates(plant_substeps=1.5)  # type: ignore[arg-type]


def test_other_sections_validate():
    with pytest.raises(ParamError, match="torque_timeout_s"):
        Safety(torque_timeout_s=0.0)
    with pytest.raises(ParamError, match="tau_max"):
        PlantParams(tau_max=(1.0, 2.0))
    with pytest.raises(ParamError, match="kp"):
        ArmParams(kp=(1.0,) * 5)
    with pytest.raises(ParamError, match="boundary_side"):
        BaseParams(boundary_side=0)


def test_aggregate_has_every_section():
    p = Params()
    assert {f.name for f in dataclasses.fields(p)} == {"paper", "rates", "safety", "plant", "arm", "base",
                                                       "localisation"}

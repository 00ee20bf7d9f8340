"""Configuration is validated when it is built, with got/expected messages."""
import math

import pytest

from rise_cbf.rise_cbf_filter.config import BoundForm, ConfigError, FilterConfig, Mode
from rise_cbf.scenarios.paper_filter import build_paper_filter


def test_paper_defaults():
    cfg = FilterConfig()
    assert (cfg.alpha, cfg.k_d, cfg.beta, cfg.d_bar, cfg.d_ub_floor, cfg.k_b) == (8.0, 2.0, 1.5, 3.0, 0.01, 10.0)
    assert cfg.mode is Mode.RISE and cfg.bound_form is BoundForm.FLOORED
    assert cfg.rate == 1.0


@pytest.mark.parametrize("name, value, expected", [
    ("alpha", 1.0, "alpha > 1"), ("alpha", 0.5, "alpha > 1"), ("k_d", 0.0, "k_d > 0"), ("k_d", -1.0, "k_d > 0"),
    ("beta", -0.1, "beta >= 0"), ("d_bar", -1.0, "d_bar >= 0"), ("k_b", 0.0, "k_b > 0"),
    ("d_ub_floor", -0.01, "d_ub_floor >= 0"), ("alpha", math.nan, "finite"), ("beta", math.inf, "finite"),
    ("mode", "adaptive", "one of 'rise', 'robust', 'model'"), ("bound_form", "x", "one of"),
])
def test_invalid_values_name_parameter_value_and_range(name, value, expected):
    with pytest.raises(ConfigError) as info:
        FilterConfig(**{name: value})
    err = info.value
    assert err.parameter == name
    assert f"parameter '{name}'" in str(err) and "got" in str(err) and expected in str(err)


def test_c_validated():
    with pytest.raises(ConfigError, match="parameter 'c': got 0.0, expected"):
        build_paper_filter(FilterConfig(), c=0.0)

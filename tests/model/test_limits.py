import math

import pytest

from drinsgen.model.limits import require_positive


@pytest.mark.parametrize("value,or_zero", [(1e-300, False), (0.0, True), (3, True)])
def test_allowed_values_pass(value, or_zero):
    require_positive("x.y_s", value, or_zero=or_zero)


@pytest.mark.parametrize("value,or_zero,allowed", [(0.0, False, "> 0"), (-1, True, ">= 0"),
                                                   (math.nan, False, "> 0"), (math.nan, True, ">= 0")])
def test_refusals_name_the_field_the_value_and_what_is_allowed(value, or_zero, allowed):
    with pytest.raises(ValueError) as ex:
        require_positive("trajectory.roll_period_s", value, or_zero=or_zero)
    assert str(ex.value) == f"trajectory.roll_period_s: {value!r}; allowed: {allowed}"

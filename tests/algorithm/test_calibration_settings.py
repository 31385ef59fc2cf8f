"""The settings of issue 15 under check_settings: 'auto', diversity_aggregate, multiplier_lr_scale, archive_start_fraction.

Seen failing: with _auto_or accepting 'auto' whatever the archives, the refusal case passes silently;
with the multiplier_lr_scale rule not reading delta, delta=0 is accepted.
"""

import pytest

from rllib_sipo.algorithm.settings import SIPOSettingsError, check_settings

ARCHIVES = {"archives": ["run/archives/archive_1.parquet"]}


def test_auto_is_accepted_before_archives_and_refused_with_them():
    check_settings({"delta": "auto", "alpha": "auto"})
    for name in ("delta", "alpha"):
        with pytest.raises(
            SIPOSettingsError, match=rf"{name}='auto' is invalid: 'auto' is chosen by the population driver"
        ):
            check_settings({"delta": 1.0, **{name: "auto"}, **ARCHIVES})
    with pytest.raises(SIPOSettingsError, match="alpha='often' is invalid"):
        check_settings({"alpha": "often"})


@pytest.mark.parametrize(
    "values, match",
    [
        (
            {"diversity_aggregate": "median"},
            r"diversity_aggregate='median' is invalid: it must be one of \['mean', 'sum', 'excess'\]",
        ),
        ({"multiplier_lr_scale": "relative"}, r"multiplier_lr_scale='relative' is invalid: it must be one of"),
        (
            {"multiplier_lr_scale": "delta", "delta": 0, "diversity_measure": "wd", **ARCHIVES},
            "divides the dual step by",
        ),
        ({"archive_start_fraction": 1.5}, r"archive_start_fraction=1.5 is invalid: .* < 1"),
        ({"archive_start_fraction": -0.1}, r"archive_start_fraction=-0.1 is invalid"),
    ],
)
def test_bad_values_name_the_rule_and_the_fix(values, match):
    with pytest.raises(SIPOSettingsError, match=match):
        check_settings(values)


def test_good_values_pass():
    check_settings({"diversity_aggregate": "mean", "multiplier_lr_scale": "delta", "delta": 2.0, **ARCHIVES})
    check_settings({"archive_start_fraction": 0.05})

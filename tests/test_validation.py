"""Bad input raises ValueError naming the parameter and the allowed range."""

from __future__ import annotations

import pytest

from rotorfdi_bench.physics.fe import STEEL, Material
from rotorfdi_bench.physics.rotor import Bearing, Disc, RotorConfig, Sensor, ShaftSection, Unbalance
from rotorfdi_bench.physics.statespace import modal_state_space

SHAFT = (ShaftSection(0.3, 0.01),)
BRG = (Bearing(0.0, 1e6, 1e6), Bearing(0.3, 1e6, 1e6))


@pytest.mark.parametrize(
    "factory, match",
    [
        (lambda: ShaftSection(0.0, 0.01), r"length_m must be .*> 0"),
        (lambda: ShaftSection(-0.1, 0.01), r"length_m"),
        (lambda: ShaftSection(0.1, 0.0), r"outer_diameter_m must be .*> 0"),
        (
            lambda: ShaftSection(0.1, 0.01, 0.02),
            r"inner_diameter_m must lie in \[0, outer_diameter_m",
        ),
        (lambda: Disc(0.1, 0.0, 1e-3, 1e-3), r"mass_kg must be .*> 0"),
        (lambda: Disc(0.1, -1.0, 1e-3, 1e-3), r"mass_kg"),
        (lambda: Disc.from_geometry(0.1, -0.1, 0.01), r"outer_diameter_m"),
        (lambda: Disc.from_geometry(0.1, 0.1, 0.0), r"width_m"),
        (lambda: Bearing(0.0, 0.0, 1e6), r"kxx must be .*> 0"),
        (lambda: Sensor("s", 0.1, "z"), r"direction must be one of \('x', 'y'\)"),
        (lambda: Unbalance(0.1, -1e-6), r"magnitude_kg_m must be .*>= 0"),
        (lambda: Material(-1.0, 80e9, 7800.0), r"youngs_modulus_pa"),
        (
            lambda: Material.from_poisson(210e9, 0.7, 7800.0),
            r"poisson_ratio must lie in \(-1, 0.5\)",
        ),
    ],
)
def test_component_errors(factory, match):
    with pytest.raises(ValueError, match=match):
        factory()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (
            {"discs": (Disc(0.5, 1.0, 1e-3, 1e-3, name="far"),)},
            r"Disc 'far': position_m must lie on the shaft, in \[0, 0.3\] m",
        ),
        (
            {"bearings": (Bearing(0.31, 1e6, 1e6, name="b9"),)},
            r"Bearing 'b9': position_m must lie on the shaft",
        ),
        ({"sensors": (Sensor("s1", 0.4, "x"),)}, r"Sensor 's1': position_m must lie on the shaft"),
        ({"bearings": ()}, r"bearings: a rotor needs at least one bearing"),
        ({"modal_damping_ratio": 1.5}, r"modal_damping_ratio must lie in \[0, 1\)"),
        ({"sections": ()}, r"sections must contain at least one"),
    ],
)
def test_config_errors(kwargs, match):
    base = {"sections": SHAFT, "bearings": BRG}
    base.update(kwargs)
    with pytest.raises(ValueError, match=match):
        RotorConfig(**base)


def test_model_level_errors(rig4):
    with pytest.raises(ValueError, match=r"position_m must lie on the shaft, in \[0, 0.32\] m"):
        rig4.point_force_matrix(0.5)
    with pytest.raises(ValueError, match=r"disc must be one of \['left', 'right'\]"):
        rig4.disc("middle")
    with pytest.raises(ValueError, match=r"n_modes must be an integer in \[1, "):
        modal_state_space(rig4, 0)
    with pytest.raises(ValueError, match=r"n_sensors must be one of \(4, 8\)"):
        from rotorfdi_bench.physics.rig import paper_rig

        paper_rig(6)


def test_state_space_shape_errors_name_the_matrix(rig4):
    from rotorfdi_bench.physics.statespace import validate_state_space

    m = modal_state_space(rig4, 8)
    with pytest.raises(ValueError, match=r"Ag must have shape \(16, 16\)"):
        validate_state_space(m.A0, m.Ag[:4], m.B, m.C)
    with pytest.raises(ValueError, match=r"C must have shape \(n_outputs, 16\)"):
        validate_state_space(m.A0, m.Ag, m.B, m.C[:, :3])
    assert STEEL.poisson_ratio == pytest.approx(0.3)


# -- the shared helpers (rotorfdi_bench.utils.validation) ---------------------------------
@pytest.mark.parametrize(
    "call, message",
    [
        (lambda V: V.check_positive("length_m", -0.1, "m"),
         "length_m must be a finite number > 0 m, got -0.1"),
        (lambda V: V.check_nonnegative("noise_std_m", float("nan"), "m"),
         "noise_std_m must be a finite number >= 0 m, got nan"),
        (lambda V: V.check_range("zeta", 1.5, 0.0, 1.0, hi_open=True),
         "zeta must lie in [0, 1), got 1.5"),
        (lambda V: V.check_range("p", 0.75, -1.0, 0.5, lo_open=True, hi_open=True),
         "p must lie in (-1, 0.5), got 0.75"),
        (lambda V: V.check_range("inner_diameter_m", 0.02, 0.0, 0.01, hi_open=True, unit="m",
                                 hi_name="outer_diameter_m"),
         "inner_diameter_m must lie in [0, outer_diameter_m=0.01) m, got 0.02"),
        (lambda V: V.check_range("x", 5.0, hi=4.0), "x must be a finite number <= 4, got 5.0"),
        (lambda V: V.check_int("n_modes", 0, 1, 72),
         "n_modes must be an integer in [1, 72], got 0"),
        (lambda V: V.check_int("n", 2.5, 1), "n must be an integer >= 1, got 2.5"),
        (lambda V: V.check_int("n", True, 0), "n must be an integer >= 0, got True"),
        (lambda V: V.check_finite("angle_rad", float("inf"), "rad"),
         "angle_rad must be a finite number rad, got inf"),
        (lambda V: V.check_nonnegative("width_m", "0.1", "m"),
         "width_m must be a finite number >= 0 m, got '0.1'"),
        (lambda V: V.check_choice("direction", "z", ("x", "y")),
         "direction must be one of ('x', 'y'), got 'z'"),
        (lambda V: V.check_choice("disc", [1], {"left", "right"}), "disc must be one of"),
    ],
)
def test_validation_helpers_name_parameter_range_and_value(call, message):
    from rotorfdi_bench.utils import validation as V

    with pytest.raises(ValueError) as err:
        call(V)
    assert str(err.value).startswith(message)


def test_validation_helpers_return_the_checked_value():
    import numpy as np

    from rotorfdi_bench.utils import validation as V

    assert V.check_int("n", 3.0, 1) == 3 and isinstance(V.check_int("n", np.int64(3), 1), int)
    assert V.check_range("x", np.float64(0.25), 0, 1) == 0.25
    assert V.check_range("x", 1.0, 0, 1) == 1.0 and V.check_range("x", 0, 0, 1) == 0.0
    with pytest.raises(ValueError):
        V.check_range("x", 1.0, 0, 1, hi_open=True)
    with pytest.raises(ValueError):
        V.check_range("x", 0.0, 0, 1, lo_open=True)
    assert V.check_choice("n_sensors", 4, (4, 8)) == 4


def test_scenario_errors_name_value_and_range():
    from rotorfdi_bench.episodes.scenario import get_scenario

    quick = get_scenario("quick")
    with pytest.raises(ValueError, match=r"speed_max_rad_s must be a finite number >= "
                                         r"speed_min_rad_s=500 rad/s, got 400.0"):
        quick.replace(speed_min_rad_s=500.0, speed_max_rad_s=400.0)
    with pytest.raises(ValueError, match=r"variation_damping must lie in \[0, 0.3\], got -0.1"):
        quick.replace(variation_damping=-0.1)
    with pytest.raises(ValueError, match=r"nominal_modes must be an integer in \[1, 72\], got 2.5"):
        quick.replace(nominal_modes=2.5)
    with pytest.raises(ValueError, match=r"fault_position_m must be a position in m or one of "
                                         r"\['left_disc', 'right_disc'\], got 'middle'"):
        quick.replace(fault_position_m="middle")


def test_check_fields_checks_declared_ranges_in_field_order():
    """checked_field / positive_field / nonnegative_field + check_fields (utils.validation)."""
    import dataclasses

    from rotorfdi_bench.utils.validation import (
        check_fields,
        checked_field,
        nonnegative_field,
        positive_field,
    )

    @dataclasses.dataclass(frozen=True)
    class Part:
        width_m: float = positive_field("m")
        gap_m: float = checked_field(0.0, lo=0.0, hi_field="width_m", hi_open=True, unit="m")
        count: int = checked_field(1, lo=1, integer=True)
        side: str = checked_field("left", choices=("left", "right"))
        offset_m: float = nonnegative_field("m", 0.0)
        label: str = "part"  # no rule: not checked

        def __post_init__(self) -> None:
            check_fields(self)

    assert Part(0.1, 0.05, 2, "right", label=None).count == 2
    cases = [
        ({"width_m": 0.0}, r"^Part\.width_m must be a finite number > 0 m, got 0\.0$"),
        ({"width_m": 0.1, "gap_m": 0.1}, r"^Part\.gap_m must lie in \[0, width_m=0\.1\) m"),
        ({"width_m": 0.1, "count": 1.5}, r"^Part\.count must be an integer >= 1, got 1\.5$"),
        ({"width_m": 0.1, "side": "up"}, r"^Part\.side must be one of \('left', 'right'\)"),
        ({"width_m": 0.1, "offset_m": -1.0}, r"^Part\.offset_m must be a finite number >= 0 m"),
        # the first bad field in declaration order is reported
        ({"width_m": -1.0, "count": 0}, r"^Part\.width_m"),
    ]
    for kwargs, match in cases:
        with pytest.raises(ValueError, match=match):
            Part(**kwargs)
    with pytest.raises(TypeError):
        Part()  # no default: a required field

    obj = Part(0.1)
    object.__setattr__(obj, "width_m", float("nan"))
    with pytest.raises(ValueError, match=r"^width_m must be a finite number > 0 m"):
        check_fields(obj, prefix="")

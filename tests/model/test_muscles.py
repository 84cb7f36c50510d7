import math
import warnings

import numpy as np
import pytest

from exoapp.errors import InputError, ModelError
from exoapp.model.muscles import ModelWarning, builtin_models, load_model

CANON = ["iliopsoas", "gluteus", "hamstrings", "biceps_femoris_short_head",
         "rectus_femoris", "vasti", "gastrocnemius", "soleus", "tibialis_anterior"]


def test_thesis_model_matches_tables(model):
    assert list(model.names) == CANON
    assert model.f_max.tolist() == [1850, 2370, 2190, 400, 1000, 5200, 1600, 3600, 1100]
    th, tk, ta = 0.3, -1.1, 0.2
    a = model.moment_arms([th, tk, ta])
    e = math.exp(-2 * tk * tk) * math.sin(-tk)
    expect = np.zeros((3, 9))
    expect[0, 0] = 0.00233 * th**2 - 0.00223 * th - 0.0275
    expect[0, 1] = -0.0098 * th**2 - 0.0054 * th + 0.0413
    expect[0, 2] = -0.020 * th**2 - 0.024 * th + 0.055
    expect[0, 4] = 0.025 * th**2 + 0.041 * th + 0.040
    expect[1, 2] = -0.0098 * tk**2 - 0.021 * tk + 0.028
    expect[1, 3] = -0.008 * tk**2 - 0.027 * tk + 0.014
    expect[1, 4] = -0.058 * e - 0.0284
    expect[1, 5] = -0.070 * e - 0.0250
    expect[1, 6] = 0.018
    expect[2, 6] = 0.053
    expect[2, 7] = 0.035
    expect[2, 8] = 0.013 * (ta + 0.637) - 0.035
    np.testing.assert_allclose(a, expect, atol=1e-15)


def test_rectus_femoris_hip_sign_is_flagged_once():
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always", ModelWarning)
        m = load_model()
    assert len(m.warnings) == 1 and "rectus_femoris.hip" in m.warnings[0]
    assert any("rectus_femoris.hip" in str(x.message) for x in w)
    corrected = load_model("thesis_corrected")
    assert corrected.warnings == ()
    assert corrected.moment_arms([0.2, -1, 0])[0, 4] < 0
    assert {"thesis", "thesis_corrected"} <= set(builtin_models())


def _write(tmp_path, text):
    p = tmp_path / "m.toml"
    p.write_text(text)
    return p


BASE = """
name = "t"
[joints]
hip = { range_rad = [-0.5, 1.0] }
knee = { range_rad = [-2.0, 0.0] }
ankle = { range_rad = [-0.5, 0.5] }
[muscles.vasti]
f_max_N = 5200
knee = { function = "extensor", form = "const", value = -0.03 }
"""


@pytest.mark.parametrize("edit, key", [
    (("f_max_N = 5200", "f_max_N = -1"), "muscles.vasti.f_max_N"),
    (("f_max_N = 5200", "f_max_N = 'big'"), "muscles.vasti.f_max_N"),
    (("form = \"const\"", "form = \"spline\""), "muscles.vasti.knee.form"),
    (("function = \"extensor\"", "function = \"rotator\""), "muscles.vasti.knee.function"),
    (("value = -0.03", "valu = -0.03"), "muscles.vasti.knee.valu"),
    (("f_max_N = 5200", "f_max_N = 5200\ncolour = 1"), "muscles.vasti.colour"),
    (("knee = { range_rad = [-2.0, 0.0] }", "knee = { range_rad = [0.0, -2.0] }"),
     "joints.knee.range_rad"),
    (("value = -0.03", "value = nan"), "muscles.vasti.knee.value"),
])
def test_malformed_model_names_file_and_key(tmp_path, edit, key):
    p = _write(tmp_path, BASE.replace(*edit))
    with pytest.raises(ModelError) as e:
        load_model(p)
    msg = str(e.value)
    assert str(p) in msg and key in msg and "\n" not in msg


@pytest.mark.parametrize("rng", ["[-150, 10]", "[-2.0, 7.0]", "[-120.0, 0.0]"])
def test_a_joint_range_in_degrees_is_refused_with_a_hint(tmp_path, rng):
    p = _write(tmp_path, BASE.replace("knee = { range_rad = [-2.0, 0.0] }",
                                      f"knee = {{ range_rad = {rng} }}"))
    with pytest.raises(ModelError) as e:
        load_model(p)
    msg = str(e.value)
    assert str(p) in msg and "joints.knee.range_rad" in msg and "\n" not in msg
    assert "looks like degrees" in msg and "2 pi" in msg
    # a range at the edge of the plausible still loads
    ok = _write(tmp_path, BASE.replace("[-2.0, 0.0]", "[-6.28, 0.0]"))
    assert load_model(ok).joint_ranges_rad["knee"] == (-6.28, 0.0)


def test_model_file_errors(tmp_path):
    with pytest.raises(ModelError, match="cannot read"):
        load_model(tmp_path / "missing.toml")
    with pytest.raises(ModelError, match="not valid TOML"):
        load_model(_write(tmp_path, "name = \n"))


def test_posture_checks(model):
    model.check_posture([0, -1.0, 0])
    with pytest.raises(InputError, match="knee angle 0.5"):
        model.check_posture([0, 0.5, 0])
    with pytest.raises(InputError, match="finite"):
        model.check_posture([0, float("nan"), 0])


@pytest.mark.parametrize("arm, key, unit", [
    # the rectus femoris' knee offset -0.0284 m typed in cm: "OK", then -2973 N m capacity
    ('form = "expsin", amplitude = -0.058, rate = -2.0, offset = -2.84',
     "muscles.vasti.knee.offset", "cm"),
    ('form = "const", value = -30.0', "muscles.vasti.knee.value", "mm"),
    ('form = "poly", coeffs = [-3.0, -1.0, -0.5]', "muscles.vasti.knee", "cm"),
    ('form = "const", value = -500.0', "muscles.vasti.knee.value", None),
])
def test_an_implausible_moment_arm_is_refused_with_a_unit_hint(tmp_path, arm, key, unit):
    p = _write(tmp_path, BASE.replace('form = "const", value = -0.03', arm))
    with pytest.raises(ModelError) as e:
        load_model(p)
    msg = str(e.value)
    assert str(p) in msg and f"key '{key}" in msg and "\n" not in msg
    assert "vasti" in msg and "knee moment arm" in msg and "0.15 m" in msg
    if unit:
        assert f"like {unit}?" in msg
    else:
        assert "looks like" not in msg and "look like" not in msg


def test_every_shipped_model_is_within_the_moment_arm_bounds(tmp_path):
    from exoapp.model.muscles import MAX_MOMENT_ARM_M
    for name in builtin_models():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ModelWarning)
            m = load_model(name)
        for mu in m.muscles:
            for a in mu.arms:
                lo, hi = m.joint_ranges_rad[a.joint]
                assert max(abs(a(t)) for t in np.linspace(lo, hi, 50)) <= \
                    MAX_MOMENT_ARM_M[a.joint]
    # a plausible large arm still loads
    ok = BASE.replace('value = -0.03', 'value = -0.14')
    assert load_model(_write(tmp_path, ok)).muscles[0].arms[0].params == (-0.14,)

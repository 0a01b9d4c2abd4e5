"""Parameter validation, immutability and serialisation (model/parameters.py)."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from tcp_muscle.model import presets
from tcp_muscle.model.parameters import Params, parameter_table, rope_envelope_radius

TABLE = parameter_table()
NUMERIC = [r for r in TABLE if r["choices"] is None and r["name"] not in ("n_bundles",
                                                                           "m_filaments")]
CHOICE = [r for r in TABLE if r["choices"] is not None]


def _assert_names(exc: pytest.ExceptionInfo, name: str, value, *fragments: str) -> None:
    msg = str(exc.value)
    assert f"'{name}'" in msg, msg
    assert repr(value) in msg, msg
    assert "allowed" in msg, msg
    for f in fragments:
        assert f in msg, msg


def test_table_covers_every_field_with_metadata():
    names = [r["name"] for r in TABLE]
    assert names == [f.name for f in dataclasses.fields(Params)]
    for r in TABLE:
        assert r["unit"] is not None and r["description"]
        assert r["choices"] is not None or r["name"] in ("n_bundles", "m_filaments") or (
            r["lo"] is not None and r["hi"] is not None)
    Params()  # the defaults themselves are valid


def _below(r):
    lo = r["lo"]
    return lo if r["lo_open"] else lo - max(1.0, abs(lo)) * 1e-3


def _above(r):
    hi = r["hi"]
    return hi if r["hi_open"] else hi + max(1.0, abs(hi)) * 1e-3


@pytest.mark.parametrize("row", NUMERIC, ids=lambda r: r["name"])
def test_numeric_field_below_range(row):
    v = _below(row)
    with pytest.raises(ValueError) as exc:
        Params(**{row["name"]: v})
    _assert_names(exc, row["name"], v, f"{row['lo']:g}", f"{row['hi']:g}")


@pytest.mark.parametrize("row", NUMERIC, ids=lambda r: r["name"])
def test_numeric_field_above_range(row):
    v = _above(row)
    with pytest.raises(ValueError) as exc:
        Params(**{row["name"]: v})
    _assert_names(exc, row["name"], v, f"{row['lo']:g}", f"{row['hi']:g}")


@pytest.mark.parametrize("row", NUMERIC, ids=lambda r: r["name"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), "1.0", True, None])
def test_numeric_field_non_finite_or_wrong_type(row, bad):
    with pytest.raises(ValueError) as exc:
        Params(**{row["name"]: bad})
    _assert_names(exc, row["name"], bad)


@pytest.mark.parametrize("row", CHOICE, ids=lambda r: r["name"])
def test_choice_field_bad_value(row):
    good = row["choices"][0]
    bads = ["nonsense", 0, 2.5] if not isinstance(good, bool) else [1, 0, "True", None]
    if isinstance(good, int) and not isinstance(good, bool):
        bads += [True, 1.0]
    for bad in bads:
        with pytest.raises(ValueError) as exc:
            Params(**{row["name"]: bad})
        _assert_names(exc, row["name"], bad, *(repr(c) for c in row["choices"]))


@pytest.mark.parametrize("row", CHOICE, ids=lambda r: r["name"])
def test_choice_field_every_allowed_value_accepted(row):
    for c in row["choices"]:
        kw = {row["name"]: c}
        if row["name"] == "structure" and c == "monofilament":
            kw.update(n_bundles=1, m_filaments=1)
        assert getattr(Params(**kw), row["name"]) == c


def test_numpy_integer_handedness_accepted():
    assert Params(eta_f=np.int64(-1)).eta_f == -1


@pytest.mark.parametrize("name", ["n_bundles", "m_filaments"])
@pytest.mark.parametrize("bad", [1, 0, -3, 65, 2.0, 2.5, "3", True])
def test_counts_must_be_integers_at_least_two(name, bad):
    with pytest.raises(ValueError) as exc:
        Params(**{name: bad})
    _assert_names(exc, name, bad, "integer")


@pytest.mark.parametrize("name", ["n_bundles", "m_filaments"])
def test_monofilament_counts_must_be_one(name):
    with pytest.raises(ValueError) as exc:
        presets.monofilament(**{name: 2})
    _assert_names(exc, name, 2, "1 for a monofilament")


@pytest.mark.parametrize("kw", [dict(E2=2e10), dict(nu12=0.49, E2=1e10, E1=1e9),
                                dict(nu23=0.99, nu12=0.3)])
def test_non_positive_definite_elastic_constants(kw):
    p = dict(E1=2.351e9, E2=1.893e9, nu12=0.374, nu23=0.45)
    p.update(kw)
    nu12, nu23, E1, E2 = p["nu12"], p["nu23"], p["E1"], p["E2"]
    # the closed-form criterion for the transversely isotropic compliance
    assert not (1 - nu23 - 2 * nu12**2 * E2 / E1 > 0 and -1 < nu23 < 1)
    with pytest.raises(ValueError) as exc:
        Params(**kw)
    msg = str(exc.value)
    for n in ("E1", "E2", "G12", "G23", "nu12", "nu23"):
        assert f"'{n}'" in msg
    assert "positive definite" in msg and "allowed" in msg


def test_elastic_constants_just_inside_positive_definite_accepted():
    # 1 - nu23 - 2 nu12^2 E2/E1 = 0.01 > 0
    nu12, E1 = 0.374, 2.351e9
    E2 = (1 - 0.45 - 0.01) * E1 / (2 * nu12**2)
    assert Params(E2=E2).E2 == E2


@pytest.mark.parametrize("factor", [0.5, 1.0])
def test_coil_radius_not_above_envelope(factor):
    a = rope_envelope_radius(Params())
    R = a * factor
    with pytest.raises(ValueError) as exc:
        Params(coil_radius=R)
    _assert_names(exc, "coil_radius", R, "envelope")
    assert f"{a:.6g}" in str(exc.value)


def test_coil_angle_below_contact_angle():
    p = Params()
    a = rope_envelope_radius(p)
    th_contact = math.atan(a / (math.pi * p.coil_radius))
    bad = 0.9 * th_contact
    with pytest.raises(ValueError) as exc:
        p.replace(coil_angle=bad)
    _assert_names(exc, "coil_angle", bad, f"{th_contact:.6g}")
    assert p.replace(coil_angle=1.01 * th_contact).coil_angle == 1.01 * th_contact


def test_params_immutable():
    p = presets.paper_3x3()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.E1 = 1.0  # type: ignore[misc]
    q = p.replace(E1=3e9)
    assert p.E1 == 2.351e9 and q.E1 == 3e9


def test_replace_validates():
    with pytest.raises(ValueError):
        presets.paper_3x3().replace(filament_angle=-0.1)


@pytest.mark.parametrize("make", [presets.paper_3x3, presets.fem_single_fiber,
                                  presets.monofilament])
def test_json_round_trip(make, tmp_path):
    p = make(eta_b=-1, bending="wire_rope", coil_chirality=-1)
    path = tmp_path / "p.json"
    text = p.to_json(str(path))
    assert json.loads(text) == json.loads(path.read_text())
    assert Params.from_json(str(path)) == p
    # the wrapped form {"params": {...}}
    wrapped = tmp_path / "w.json"
    wrapped.write_text(json.dumps({"params": json.loads(text), "note": "x"}))
    assert Params.from_json(str(wrapped)) == p


def test_unknown_keys_rejected(tmp_path):
    d = presets.paper_3x3().to_dict()
    d["coil_raduis"] = 1e-3
    with pytest.raises(ValueError, match="coil_raduis"):
        Params.from_dict(d)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(d))
    with pytest.raises(ValueError, match="coil_raduis"):
        Params.from_json(str(path))


class _Recorder:
    """A parameter set that records which fields are read."""

    def __init__(self, p):
        object.__setattr__(self, "_p", p)
        object.__setattr__(self, "read", set())

    def __getattr__(self, name):
        if name in {f.name for f in dataclasses.fields(Params)}:
            self.read.add(name)
        return getattr(self._p, name)


def _variants():
    for name in presets.PRESETS:
        p = presets.get(name)
        yield p
        yield p.replace(heat_loss_model="natural", radiation_view="helix")
        yield p.replace(rope_coupling=True, symmetrize_rope=True)
        yield p.replace(bending="wire_rope", end_condition="torque_free", coil_chirality=-1)


def test_cross_field_checks_read_no_field_only_parameter():
    from tcp_muscle.model.parameters import FIELD_ONLY_CHECKS, cross_field_checks

    read = set()
    for p in _variants():
        rec = _Recorder(p)
        cross_field_checks(rec)
        read |= rec.read
    assert {"E1", "coil_radius", "T_ref", "radiation_view"} <= read   # the recorder records
    assert not read & FIELD_ONLY_CHECKS


def test_reused_cross_field_checks_equal_fresh_ones():
    from tcp_muscle.model.parameters import FIELD_ONLY_CHECKS
    from tcp_muscle.model.section import compute_section_constants, section_constants

    base = presets.get("paper_3x3")
    for k in sorted(FIELD_ONLY_CHECKS):
        v = getattr(base, k)
        if isinstance(v, float):
            q = base.replace(**{k: v * 0.9 if v else 0.1})
            assert section_constants(q) == compute_section_constants(q), k
    # a bad value of a field-only parameter, its other values known good: the same message
    with pytest.raises(ValueError, match=r"^parameter 'h_conv' = -1\.0 is out of range; "
                       r"allowed: \(0, 100000\) W/\(m2\.K\)$"):
        base.replace(h_conv=-1.0)
    # a cross-field failure after a passing set with the same other values still raises
    with pytest.raises(ValueError, match="parameter 'coil_radius' = .* rope envelope radius"):
        base.replace(h_conv=30.0, coil_radius=0.1e-3)

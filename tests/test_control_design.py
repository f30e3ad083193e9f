"""--T auto and manual T: the largest safe T, the binding constraint, refusals with reasons."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from control.design import REL_TOL, DesignRequest, UnsafeDesign, build_evaluator, synthesize
from errors import ConfigError
from ident.model_file import ModelFile, paper_model_file

FAST = dict(angles=4, radii=(0.0, 1.0), freq_points=200)


@pytest.fixture(scope="module")
def compact_model():
    mf = paper_model_file()
    return ModelFile("voltage", mf.joint_names, mf.compact, mf.nominal_K)


@pytest.fixture(scope="module")
def auto(compact_model):
    return synthesize(compact_model, DesignRequest(**FAST))


def test_auto_T_is_the_largest_accepted_per_joint(compact_model, auto):
    assert auto.accepted and not auto.forced
    ev, _, _ = build_evaluator(compact_model, DesignRequest(**FAST))
    assert ev.evaluate(auto.T, full=True).ok
    for i in range(3):
        up = auto.T.copy()
        up[i] *= 1 + 2 * REL_TOL
        assert not ev.evaluate(up, full=True).ok, f"joint {i + 1} could go higher"
        for f in (0.25, 0.5, 0.9):                       # and every smaller T is accepted too
            down = auto.T.copy()
            down[i] *= f
            assert ev.evaluate(down, full=True).ok


def test_auto_T_reports_what_binds_and_the_margins(auto):
    for i, b in enumerate(auto.binding):
        assert b.startswith("at T = ") and "margin: Ms" in b
    ev = auto.evaluation
    assert np.all(ev.Ms <= 2.0) and np.all(ev.Ms > 1.95)        # at the margin, not below it by accident
    assert ev.spectral_radius < 1 and np.all(ev.noise_gain <= 1.0) and np.all(ev.v_peak <= 10.0)
    cert = auto.certificate()
    assert cert["verdict"] == "accepted" and not cert["reasons"]
    assert cert["discrete"]["joints"]["joint1"]["modulus_margin"] == pytest.approx(1 / ev.Ms[0])
    assert cert["continuous"]["prop1"]["holds"] is True
    # T on the order the margin allows at 16 ms, far above the paper's hand-picked 2 and 3
    assert np.all(auto.T > 10) and np.all(auto.T < 100)


def test_a_safe_manual_T_is_accepted_and_an_unsafe_one_refused_with_reasons(compact_model, auto):
    ok = synthesize(compact_model, DesignRequest(T=[3.0, 3.0, 3.0], **FAST))
    assert ok.accepted and ok.binding == [None] * 3
    with pytest.raises(UnsafeDesign) as exc:
        synthesize(compact_model, DesignRequest(T=80.0, **FAST))
    msg = str(exc.value)
    assert "refused" in msg and "Ms =" in msg and "--force" in msg and "largest safe T" in msg
    assert str(np.round(auto.T, 3).tolist()) in msg


def test_force_accepts_a_refused_T_loudly(compact_model):
    d = synthesize(compact_model, DesignRequest(T=80.0, force=True, **FAST))
    assert d.forced and not d.accepted
    assert any(w.startswith("FORCED") for w in d.warnings)
    cert = d.certificate()
    assert cert["verdict"] == "forced" and cert["reasons"]


def test_input_and_noise_bounds_bind_when_tight(compact_model, auto):
    d = synthesize(compact_model, DesignRequest(vmax=7.0, **FAST))
    assert np.all(d.evaluation.v_peak <= 7.0)
    assert "input: task peak" in d.binding[2] and d.T[2] < auto.T[2]
    d = synthesize(compact_model, DesignRequest(noise_gain_max=0.6, **FAST))
    assert np.all(d.evaluation.noise_gain <= 0.6)
    assert "noise: ||Gn||_2" in d.binding[2]


def test_with_a_computation_delay_no_T_is_safe_for_eq23(compact_model):
    """Joint 3's velocity loop (K3 = 20 against a 10 ms time constant) has Ms > 3 at 16 ms with a
    one-sample delay, whatever T: the synthesiser says so instead of returning a design."""
    with pytest.raises(UnsafeDesign, match="even T = 0.05.*Ms = 3.*velocity loop itself"):
        synthesize(compact_model, DesignRequest(delay_samples=1, **FAST))
    with pytest.raises(UnsafeDesign, match="raise it or slow the task"):
        synthesize(compact_model, DesignRequest(vmax=3.0, **FAST))
    d = synthesize(compact_model, DesignRequest(delay_samples=1, variant="dob", **FAST))
    assert d.accepted                                  # the observer aligns with the delay
    assert d.certificate()["continuous"]["prop2"]["holds"] is None


@pytest.mark.parametrize("change, match", [
    (dict(U=0.8), "U < 0"),
    (dict(T=-1.0), "T > 0"),
    (dict(T=[1.0, 0.0, 1.0]), "T > 0"),
    (dict(T="fast"), "'auto'"),
    (dict(T=[1.0, 2.0]), "one per joint"),
    (dict(Ts=0.0), "--Ts"),
    (dict(vmax=-3.0), "--vmax"),
    (dict(variant="pid"), "--variant"),
    (dict(max_sensitivity=0.9), "--max-sensitivity"),
])
def test_bad_requests_are_clear_errors(compact_model, change, match):
    with pytest.raises(ConfigError, match=match):
        synthesize(compact_model, DesignRequest(**{**FAST, **change}))


def test_a_model_with_zero_inertia_is_refused_with_the_reason():
    mf = paper_model_file()
    bad = ModelFile("voltage", mf.joint_names, replace(mf.compact, inertia=np.array([3.0, 2.5, 0.0])),
                    mf.nominal_K)
    with pytest.raises(ConfigError, match="PAPER_NOTES section 5 reads 0.2"):
        synthesize(bad, DesignRequest(**FAST))

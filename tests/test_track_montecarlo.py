"""Monte Carlo (control/montecarlo.py): the bounds, the controller names, a pluggable backend, outputs;
and the reproduce plan (control/reproduce.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from control.montecarlo import (Bounds, MonteCarloRequest, controller_fields, markdown, montecarlo, process_mapper,
                                sample_plants, write_outputs)
from errors import ConfigError


def test_samples_stay_within_the_stated_bounds_and_repeat_with_the_seed():
    b = Bounds()
    urdf = sample_plants(200, "urdf", b, seed=4)
    assert urdf == sample_plants(200, "urdf", b, seed=4) and urdf != sample_plants(200, "urdf", b, seed=5)
    for name, bound in (("inertia", b.inertia), ("armature", b.armature), ("viscous", b.viscous),
                        ("coulomb", b.coulomb), ("input_gain", b.input_gain)):
        x = np.array([getattr(s.change, name) for s in urdf])
        assert x.min() >= 1 - bound and x.max() <= 1 + bound
        assert x.max() - x.min() > 1.6 * bound               # and they fill the range
    pay = np.array([s.payload for s in urdf])
    alpha = np.array([s.gravity_compensation for s in urdf])
    assert 0 <= pay.min() and pay.max() <= 0.2 and 0.9 <= alpha.min() and alpha.max() <= 1.0
    eq19 = sample_plants(50, "eq19", b, seed=4)
    assert all(s.change.armature == (1.0, 1.0, 1.0) and 0.5 <= s.change.config <= 1.5 for s in eq19)
    assert all(0 <= s.gravity_residual <= 0.5 for s in eq19)


def test_controller_names_map_to_track_requests():
    assert controller_fields("none") == {"no_mfcs": True}
    assert controller_fields("paper:3") == {"T": 3.0, "variant": "paper"}
    assert controller_fields("dob:5/6/7") == {"T": (5.0, 6.0, 7.0), "variant": "dob"}
    assert controller_fields("ct") == {"baseline": "ct"}
    assert controller_fields("auto", {"auto": "{}"}) == {"controller_json": "{}"}
    for bad in ("fast:3", "paper:x", "nonsense"):
        with pytest.raises(ConfigError):
            controller_fields(bad)
    with pytest.raises(ConfigError, match="relative bound"):
        Bounds(coulomb=1.2).validate()


def _square(x: int) -> int:
    return x * x


def test_the_local_backend_uses_worker_processes():
    assert sorted(process_mapper(2, progress=False)(_square, list(range(7)))) == [x * x for x in range(7)]


def test_a_custom_mapper_is_the_backend(tmp_path):
    """Any map function runs the cases; results may come back in any order."""
    seen = []

    def reversed_map(fn, cases):              # stands in for Dask's client.map / Ray's remote calls
        seen.extend(cases)
        return [fn(c) for c in reversed(cases)]

    req = MonteCarloRequest(n=2, controllers=("none", "paper:3"), plant="eq19", seed=1)
    result = montecarlo(req, mapper=reversed_map)
    assert len(seen) == 4 and {c.controller for c in seen} == {"none", "paper:3"}
    assert all(c.request.seed == 1 + c.sample for c in seen)       # the same noise for every controller
    stats = result.stats()
    assert stats["none"]["runs"] == 2 and stats["paper:3"]["failures"] == 0
    assert stats["paper:3"]["Ip_max"] < stats["none"]["Ip_median"]
    md = markdown(result)
    assert "| paper:3 | 2 | 0 |" in md and "x[0.7, 1.3]" in md
    paths = write_outputs(result, tmp_path)
    assert [p.name for p in paths] == ["montecarlo.md", "montecarlo.json", "montecarlo.png"]
    doc = json.loads(paths[1].read_text())
    assert len(doc["runs"]) == 4 and doc["bounds"]["inertia"] == 0.3
    with pytest.raises(Exception, match="already exists"):
        write_outputs(result, tmp_path)


def test_reproduce_plans_the_papers_three_cases_once_each():
    from control.reproduce import ReproduceRequest, _plan
    from control.track import PAPER_IP

    jobs, layout = _plan(ReproduceRequest(), {"auto": "a.json"}, None, None)
    keys = [j.key for j in jobs]
    assert len(keys) == len(set(keys)) and len({j.request for j in jobs}) == len(jobs)   # no run twice
    rows = layout["table"]
    assert set(rows) == {"no MFCS", "eq. 23, T = 2", "eq. 23, T = 3"}
    first = {j.key: j.request for j in jobs}
    r = first[rows["eq. 23, T = 3"][0]]
    assert (r.plant, r.T, r.noise, r.delay, r.U, r.omega) == ("eq19", 3.0, False, 0, None, None)
    assert first[rows["no MFCS"][0]].no_mfcs and PAPER_IP[None] == 0.1456296

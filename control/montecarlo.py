"""Monte Carlo robustness: the tracking experiment on N perturbed plants, per controller.

``montecarlo(MonteCarloRequest(...))`` draws ``n`` true plants with every parameter perturbed
uniformly within :class:`Bounds` (stated relative to the nominal arm), runs each controller
on each of them (``control.track``: the same circle, 16 ms sampling, noise by default) and
reports per controller the distribution of ``Ip`` (median, 90th and 95th percentile, worst)
and the failures (diverged runs, and controllers that could not even be built).

**Backends.** The work is a list of independent, picklable :class:`Case` objects and one
top-level function, :func:`run_case`. Anything with the signature of :data:`Mapper`,
``mapper(run_case, cases) -> iterable of CaseResult`` (any order), runs them:
:func:`process_mapper` (the default: all local cores, ``concurrent.futures``, a tqdm bar on
stderr) or a distributed engine, for example::

    from dask.distributed import Client                 # Dask
    client = Client("scheduler:8786")
    mapper = lambda fn, cases: client.gather(client.map(fn, cases))

    import ray                                          # Ray
    mapper = lambda fn, cases: ray.get([ray.remote(fn).remote(c) for c in cases])

Cases carry the controller as controller.json *text* (``TrackRequest.controller_json``), so
workers need the project's code but no shared file system. Neither engine is a dependency.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from control.track import PAPER_IP, PlantChange, TrackRequest, track
from errors import ConfigError, PipelineError

#: The controllers ``montecarlo`` compares by default (names: :func:`controller_fields`).
DEFAULT_CONTROLLERS = ("none", "paper:2", "paper:3", "auto", "pid", "ct")


@dataclass(frozen=True)
class Bounds:
    """Uniform perturbation bounds. Relative ones draw a factor in ``[1 - b, 1 + b]`` per joint.

    Attributes:
        inertia: links' inertials per body (urdf) or eq. 19's ``A_i``: 0.3, the synthesis
            family's +-3 sigma (``inertia_rel_std`` 0.1), so MFCS's certificate covers it.
        armature: rotor inertia (urdf): 0.3.
        viscous: ``K`` (back-EMF and friction): 0.1 (beyond the paper model's certificate,
            whose compact std is 0).
        coulomb: 0.5 (friction is the least repeatable parameter).
        input_gain: ``D`` (amplifier and torque constant): 0.1.
        config: eq. 19's configuration-term weights: 0.5.
        payload: (lo, hi) kg at the tool (urdf), unknown to eq. 16.
        gravity_compensation: (lo, hi) fraction of the nominal gravity eq. 16 cancels (urdf).
        gravity_residual: (lo, hi) fraction of the rigid arm's gravity added to eq. 19.
    """

    inertia: float = 0.3
    armature: float = 0.3
    viscous: float = 0.1
    coulomb: float = 0.5
    input_gain: float = 0.1
    config: float = 0.5
    payload: tuple[float, float] = (0.0, 0.2)
    gravity_compensation: tuple[float, float] = (0.9, 1.0)
    gravity_residual: tuple[float, float] = (0.0, 0.5)

    def validate(self) -> None:
        for name in ("inertia", "armature", "viscous", "coulomb", "input_gain", "config"):
            b = getattr(self, name)
            if not 0 <= b < 1:
                raise ConfigError(f"bound {name} = {b}: a relative bound must be in [0, 1)")
        for name in ("payload", "gravity_compensation", "gravity_residual"):
            lo, hi = getattr(self, name)
            if not lo <= hi or lo < 0:
                raise ConfigError(f"bound {name} = ({lo}, {hi}) must satisfy 0 <= lo <= hi")

    def to_dict(self) -> dict[str, Any]:
        out = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}
        out["meaning"] = "relative: factor uniform in [1 - b, 1 + b] per joint; ranges: uniform in [lo, hi]"
        return out


@dataclass(frozen=True)
class PlantSample:
    """One drawn plant: its index, the per-joint changes and the scalar ones."""

    index: int
    change: PlantChange
    payload: float = 0.0
    gravity_compensation: float | None = None
    gravity_residual: float = 0.0

    def apply(self, request: TrackRequest) -> TrackRequest:
        """``request`` run on this plant."""
        if request.plant == "urdf":
            return replace(request, change=self.change, payload=self.payload,
                           gravity_compensation=self.gravity_compensation)
        return replace(request, change=self.change, gravity_residual=self.gravity_residual)

    def to_dict(self) -> dict[str, Any]:
        return {"index": self.index, "change": self.change.to_dict(), "payload": self.payload,
                "gravity_compensation": self.gravity_compensation, "gravity_residual": self.gravity_residual}


def sample_plants(n: int, plant: str, bounds: Bounds, seed: int = 0) -> list[PlantSample]:
    """``n`` plants drawn uniformly within ``bounds`` (reproducible from ``seed``)."""
    bounds.validate()
    rng = np.random.default_rng(seed)

    def rel(b: float) -> tuple[float, float, float]:
        return tuple(float(x) for x in rng.uniform(1.0 - b, 1.0 + b, 3))

    out = []
    for i in range(n):
        change = PlantChange(inertia=rel(bounds.inertia), armature=rel(bounds.armature) if plant == "urdf" else
                             (1.0, 1.0, 1.0), viscous=rel(bounds.viscous), coulomb=rel(bounds.coulomb),
                             input_gain=rel(bounds.input_gain),
                             config=float(rng.uniform(1 - bounds.config, 1 + bounds.config)) if plant == "eq19" else 1.0)
        if plant == "urdf":
            out.append(PlantSample(i, change, float(rng.uniform(*bounds.payload)),
                                   float(rng.uniform(*bounds.gravity_compensation))))
        else:
            out.append(PlantSample(i, change, gravity_residual=float(rng.uniform(*bounds.gravity_residual))))
    return out


def controller_fields(spec: str, auto: dict[str, str] | None = None) -> dict[str, Any]:
    """The ``TrackRequest`` fields of a controller name.

    Names: ``none`` (no MFCS), ``VARIANT:T`` (``paper:3``, ``exact:3``, ``dob:3``; ``T`` one
    value or ``T1/T2/T3``), ``auto`` and ``VARIANT-auto`` (the certified ``--T auto`` design
    of that variant, given in ``auto`` as controller.json text), ``pid``, ``ct``,
    ``ct-rigid``, ``ct-compact``, ``file:PATH`` (a controller.json, read here: its text
    travels with the case).
    """
    s = spec.strip()
    if s == "none":
        return {"no_mfcs": True}
    if s in ("pid", "ct", "ct-rigid", "ct-compact"):
        return {"baseline": s}
    if s == "auto" or s.endswith("-auto"):
        text = (auto or {}).get(s)
        if text is None:
            raise ConfigError(f"controller {spec!r}: no synthesized design given for it")
        return {"controller_json": text}
    if s.startswith("file:"):
        path = Path(s[5:])
        try:
            return {"controller_json": path.read_text(encoding="utf-8")}
        except OSError as exc:
            raise ConfigError(f"controller {spec!r}: cannot read {path} ({exc})") from exc
    if ":" in s:
        variant, T = s.split(":", 1)
        if variant not in ("paper", "exact", "dob"):
            raise ConfigError(f"controller {spec!r}: variant {variant!r} is not paper, exact or dob")
        try:
            values = tuple(float(x) for x in T.split("/"))
        except ValueError as exc:
            raise ConfigError(f"controller {spec!r}: T must be a number or T1/T2/T3") from exc
        return {"T": values[0] if len(values) == 1 else values, "variant": variant}
    raise ConfigError(f"unknown controller {spec!r}: use none, paper:T, exact:T, dob:T, auto, dob-auto, pid, ct, "
                      "ct-rigid, ct-compact or file:PATH")


def synthesize_auto(specs: Sequence[str], model: str | None = None,
                    delay: int = 0) -> dict[str, str]:
    """controller.json text of every ``auto`` / ``VARIANT-auto`` name in ``specs``
    (``synthesize --T auto`` on ``model``, default the paper's model.json)."""
    from control.controller_file import controller_document
    from control.design import DesignRequest, synthesize
    from ident.model_file import file_sha256, paper_model_file, read_model_file

    out: dict[str, str] = {}
    wanted = [s for s in specs if s == "auto" or s.endswith("-auto")]
    if not wanted:
        return out
    mf = read_model_file(model) if model else paper_model_file()
    for s in wanted:
        variant = "paper" if s == "auto" else s[:-5]
        design = synthesize(mf, DesignRequest(T="auto", variant=variant, delay_samples=delay))
        doc = controller_document(design, model, file_sha256(model) if model else None)
        out[s] = json.dumps(doc, default=_json_default)
    return out


def _json_default(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    raise TypeError(type(x).__name__)


@dataclass(frozen=True)
class Case:
    """One run: a controller (by name) on one drawn plant."""

    controller: str
    sample: int
    request: TrackRequest


@dataclass(frozen=True)
class CaseResult:
    """The numbers of one run (``Ip`` None when it failed)."""

    controller: str
    sample: int
    Ip: float | None
    failed: bool
    reason: str | None
    task_error_max_m: float | None
    input_peak_V: float | None
    chattering_V: float | None
    saturated: bool


def run_case(case: Case) -> CaseResult:
    """Run one case (a top-level function: any backend can pickle it)."""
    try:
        s = track(case.request).summary
    except PipelineError as exc:   # a controller that cannot be built for this plant is a failure too
        return CaseResult(case.controller, case.sample, None, True, f"error: {exc}", None, None, None, False)
    return CaseResult(case.controller, case.sample, s["Ip"], bool(s["diverged"]), s["diverged_reason"],
                      s["task_error_max_m"], max(s["input_peak_V"]), max(s["chattering_V"]), bool(s["saturated"]))


#: ``mapper(fn, items) -> iterable of fn(item)``, in any order.
Mapper = Callable[[Callable[[Any], Any], Sequence[Any]], Iterable[Any]]


def process_mapper(jobs: int | None = None, progress: bool = True, desc: str = "montecarlo") -> Mapper:
    """All local cores (``jobs``: None = ``os.cpu_count()``; 1 = in this process), tqdm on stderr."""
    import os

    def mapper(fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterable[Any]:
        from tqdm import tqdm

        n_jobs = jobs or os.cpu_count() or 1
        bar = tqdm(total=len(items), desc=desc, unit="run", file=sys.stderr, disable=not progress, leave=False)
        out = []
        try:
            if n_jobs <= 1 or len(items) <= 1:
                for item in items:
                    out.append(fn(item))
                    bar.update()
                return out
            from concurrent.futures import ProcessPoolExecutor, as_completed

            with ProcessPoolExecutor(max_workers=min(n_jobs, len(items))) as pool:
                futures = [pool.submit(fn, item) for item in items]
                for f in as_completed(futures):
                    out.append(f.result())
                    bar.update()
            return out
        finally:
            bar.close()

    return mapper


@dataclass(frozen=True)
class MonteCarloRequest:
    """What ``pipeline.py montecarlo`` runs.

    Attributes:
        n: plants drawn.
        controllers: names (:func:`controller_fields`).
        plant: ``urdf`` (default) or ``eq19``.
        bounds: the perturbations.
        seed: plants and noise (sample ``i`` uses noise seed ``seed + i``, the same for
            every controller: they meet the same plants and the same noise).
        noise: the paper's potentiometers; delay: samples.
        model: model.json for the auto designs and the baselines (None: the paper's).
        base: the request every case starts from (the paper's circle by default).
    """

    n: int = 50
    controllers: tuple[str, ...] = DEFAULT_CONTROLLERS
    plant: str = "urdf"
    bounds: Bounds = field(default_factory=Bounds)
    seed: int = 0
    noise: bool = True
    delay: int = 0
    model: str | None = None
    base: TrackRequest = field(default_factory=TrackRequest)

    def validate(self) -> None:
        if self.n < 1:
            raise ConfigError(f"--n {self.n}: at least one plant")
        if not self.controllers:
            raise ConfigError("--controllers: give at least one controller")
        if self.plant not in ("urdf", "eq19"):
            raise ConfigError(f"--plant {self.plant!r}: urdf or eq19")
        self.bounds.validate()
        for s in self.controllers:
            if not (s == "auto" or s.endswith("-auto")):
                controller_fields(s)


@dataclass(frozen=True)
class MonteCarloResult:
    """Every run and the per-controller statistics."""

    request: MonteCarloRequest
    samples: list[PlantSample]
    results: list[CaseResult]
    seconds: float

    def stats(self) -> dict[str, dict[str, Any]]:
        """Per controller: runs, failures, Ip quantiles (m^2) over the runs that did not fail."""
        out = {}
        for c in self.request.controllers:
            rs = [r for r in self.results if r.controller == c]
            ips = np.array([r.Ip for r in rs if not r.failed and r.Ip is not None], float)
            q = [float(np.quantile(ips, p)) if ips.size else None for p in (0.5, 0.9, 0.95)]
            worst = max((r for r in rs if not r.failed), key=lambda r: r.Ip, default=None)
            out[c] = {"runs": len(rs), "failures": sum(r.failed for r in rs),
                      "failure_reasons": sorted({r.reason for r in rs if r.failed and r.reason}),
                      "Ip_median": q[0], "Ip_p90": q[1], "Ip_p95": q[2],
                      "Ip_max": None if worst is None else worst.Ip, "worst_sample": None if worst is None else worst.sample,
                      "below_paper_best": int(np.sum(ips < PAPER_IP[3.0])),
                      "saturated_runs": sum(r.saturated for r in rs)}
        return out

    def to_dict(self) -> dict[str, Any]:
        req = self.request
        return {"n": req.n, "plant": req.plant, "controllers": list(req.controllers), "seed": req.seed,
                "noise": req.noise, "delay": req.delay, "model": req.model, "bounds": req.bounds.to_dict(),
                "seconds": self.seconds, "stats": self.stats(), "paper_best_Ip": PAPER_IP[3.0],
                "samples": [s.to_dict() for s in self.samples],
                "runs": [asdict(r) for r in sorted(self.results, key=lambda r: (r.controller, r.sample))]}


def cases(request: MonteCarloRequest, samples: Sequence[PlantSample], auto: dict[str, str]) -> list[Case]:
    """Every (controller, plant) pair as a picklable case."""
    base = replace(request.base, plant=request.plant, noise=request.noise, delay=request.delay, model=request.model)
    out = []
    for c in request.controllers:
        fields = controller_fields(c, auto)
        for s in samples:
            out.append(Case(c, s.index, s.apply(replace(base, seed=request.seed + s.index, **fields))))
    return out


def montecarlo(request: MonteCarloRequest, mapper: Mapper | None = None, jobs: int | None = None,
               progress: bool = False) -> MonteCarloResult:
    """Run the study (module docstring); ``mapper`` defaults to :func:`process_mapper`."""
    import time

    request.validate()
    t0 = time.perf_counter()
    auto = synthesize_auto(request.controllers, request.model, request.delay)
    samples = sample_plants(request.n, request.plant, request.bounds, request.seed)
    todo = cases(request, samples, auto)
    mapper = mapper or process_mapper(jobs, progress)
    results = list(mapper(run_case, todo))
    if len(results) != len(todo):
        raise ConfigError(f"the mapper returned {len(results)} results for {len(todo)} cases")
    return MonteCarloResult(request, samples, results, time.perf_counter() - t0)


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.3g}"


def markdown(result: MonteCarloResult) -> str:
    """The per-controller table (Markdown)."""
    req = result.request
    b = req.bounds
    lines = [f"# Monte Carlo: {req.n} perturbed {req.plant} plants", "",
             f"Noise {'on' if req.noise else 'off'}, delay {req.delay}, seed {req.seed}; "
             f"{len(result.results)} runs in {result.seconds:.0f} s. Each parameter is drawn uniformly: "
             f"inertia x[{1 - b.inertia:g}, {1 + b.inertia:g}] per body, "
             + (f"armature x[{1 - b.armature:g}, {1 + b.armature:g}], " if req.plant == "urdf" else "")
             + f"viscous x[{1 - b.viscous:g}, {1 + b.viscous:g}], Coulomb x[{1 - b.coulomb:g}, {1 + b.coulomb:g}], "
               f"D x[{1 - b.input_gain:g}, {1 + b.input_gain:g}] per joint, "
             + (f"payload [{b.payload[0]:g}, {b.payload[1]:g}] kg (unknown to eq. 16), eq. 16 cancelling "
                f"[{b.gravity_compensation[0]:g}, {b.gravity_compensation[1]:g}] of the nominal gravity."
                if req.plant == "urdf" else
                f"configuration terms x[{1 - b.config:g}, {1 + b.config:g}], uncancelled gravity "
                f"[{b.gravity_residual[0]:g}, {b.gravity_residual[1]:g}] x the rigid arm's."), "",
             f"`Ip` in m^2 over the runs that did not fail; the paper's best is {PAPER_IP[3.0]} (T = 3).", "",
             "| controller | runs | failures | Ip median | Ip p90 | Ip p95 | Ip worst | below paper's best | saturated |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for c, s in result.stats().items():
        lines.append(f"| {c} | {s['runs']} | {s['failures']} | {_fmt(s['Ip_median'])} | {_fmt(s['Ip_p90'])} | "
                     f"{_fmt(s['Ip_p95'])} | {_fmt(s['Ip_max'])} | {s['below_paper_best']} | {s['saturated_runs']} |")
    reasons = {c: s["failure_reasons"] for c, s in result.stats().items() if s["failure_reasons"]}
    if reasons:
        lines += ["", "Failures:"] + [f"- {c}: {'; '.join(r)}" for c, r in reasons.items()]
    return "\n".join(lines) + "\n"


def write_outputs(result: MonteCarloResult, out_dir: str | Path, overwrite: bool = False) -> list[Path]:
    """``montecarlo.md``, ``montecarlo.json`` and ``montecarlo.png`` (Ip per controller, log scale)."""
    from atomic_io import atomic_path, check_writable, write_text_atomic
    from control.plots import _plt

    out = Path(out_dir)
    paths = [out / "montecarlo.md", out / "montecarlo.json", out / "montecarlo.png"]
    for p in paths:
        check_writable(p, overwrite)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(paths[0], markdown(result), overwrite)
    write_text_atomic(paths[1], json.dumps(result.to_dict(), indent=1) + "\n", overwrite)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(1.4 * len(result.request.controllers) + 2.5, 4.2))
    data, labels = [], []
    for c, s in result.stats().items():
        ips = [r.Ip for r in result.results if r.controller == c and not r.failed and r.Ip]
        data.append(ips or [np.nan])
        labels.append(f"{c}\n{s['failures']} failed")
    ax.boxplot(data, whis=(0, 100), tick_labels=labels)
    for i, d in enumerate(data, start=1):
        ax.plot(np.full(len(d), i) + np.random.default_rng(i).uniform(-0.15, 0.15, len(d)), d, ".", ms=3,
                color="tab:blue", alpha=0.5)
    ax.axhline(PAPER_IP[3.0], color="tab:red", ls="--", lw=1, label="paper's best (T = 3)")
    ax.set_yscale("log")
    ax.set_ylabel("Ip (m$^2$)")
    ax.set_title(f"Ip over {result.request.n} perturbed {result.request.plant} plants (whiskers: min-max)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both", axis="y")
    fig.tight_layout()
    with atomic_path(paths[2], overwrite) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return paths

"""The report of ``pipeline.py run``: one page with the tables, the plots and the links.

Everything in it is read back from the files the steps wrote (``model.json``,
``controller.json``, the run logs, the plots), so the report shows what a user would find
in the folder, and a number in it always has a file it comes from.
"""

from __future__ import annotations

import html
import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from atomic_io import write_text_atomic
from robot.compact import PAPER_EQ20_K, paper_eq19

PAPER_IP = {"no MFCS": 0.1456296, "T = 2": 0.004825857, "T = 3": 0.00285276}


def _load_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None


def _fmt(x: Any, digits: int = 4) -> str:
    if x is None:
        return "-"
    if isinstance(x, (list, tuple, np.ndarray)):
        return ", ".join(_fmt(v, digits) for v in x)
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def _table(header: list[str], rows: list[list[Any]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(_fmt(c) for c in row) + " |" for row in rows]
    return lines + [""]


def _image(out: Path, rel: str, alt: str) -> list[str]:
    return [f"![{alt}]({rel})", ""] if (out / rel).is_file() else [f"*({rel} missing)*", ""]


def _track_summary(path: Path) -> dict[str, Any] | None:
    if not path.exists():
        return None
    from ident.log_files import read_log

    meta = read_log(path).metadata
    for key in ("summary", "track_summary", "score"):
        if isinstance(meta.get(key), dict):
            return meta[key]
    return {k: meta[k] for k in ("Ip", "diverged") if k in meta} or None


def _identification(out: Path) -> list[str]:
    model = _load_json(out / "model.json")
    if model is None:
        return ["## Identification", "", "*(no model.json: the step did not finish)*", ""]
    lines = ["## Identification", ""]
    compact = model["compact"]
    paper = paper_eq19()
    lines += ["The compact model of eq. 19 (voltage units), beside the paper's printed values "
              "(joint-3 inertia read as 0.2, PAPER_NOTES section 5):", ""]
    rows = []
    for i, name in enumerate(model["joint_names"]):
        rows.append([name, compact["inertia"][i], float(paper.inertia[i]), compact["viscous"][i],
                     float(paper.viscous[i]), float(PAPER_EQ20_K[i]), compact["coulomb"][i], float(paper.coulomb[i])])
    lines += _table(["joint", "inertia", "paper", "viscous = nominal K", "paper eq. 19", "paper eq. 20 K",
                     "Coulomb", "paper"], rows)
    val = model.get("validation", {})
    rb = model.get("rigid_body") or {}
    truth = val.get("truth")
    lines += [f"Rigid-body model: {len(rb.get('base_parameters', {}).get('names', []))} base parameters, "
              f"condition number {_fmt(rb.get('condition_number'))}, physically consistent: "
              f"{rb.get('physically_consistent')}; verdict on the {val.get('on', '?')} data: "
              f"**{str(val.get('verdict', '?')).upper()}** " + ("(" + "; ".join(val.get("reasons", [])) + ")"
                                                                 if val.get("reasons") else ""), ""]
    rig = val.get("rigid_body", {})
    lines += _table(["joint", "torque RMSE (N m)", "NRMSE", "compact NRMSE"],
                    [[n, rig.get("rmse", [None] * 3)[i], rig.get("nrmse", [None] * 3)[i],
                      val.get("compact", {}).get("nrmse", [None] * 3)[i]] for i, n in enumerate(model["joint_names"])])
    if truth:
        lines += ["Against the simulator's true parameters (the log's metadata):", ""]
        lines += _table(["quantity", "error"], [
            *([[f"base parameters, median relative error ({model.get('source', {}).get('method', '?')})",
                f"{100 * truth['base_median_rel_error']:.3f} %"]]
              if "base_median_rel_error" in truth and model.get("source", {}).get("method") != "least-squares" else []),
            ["base parameters, median relative error (least squares)", f"{100 * truth['base_median_rel_error_ls']:.3f} %"],
            ["base parameters, median relative error (physically consistent)",
             f"{100 * truth['base_median_rel_error_consistent']:.3f} %"],
            ["M(q), median relative error", f"{100 * truth['mass_matrix_median_rel_error']:.3f} %"],
            ["g(q), median relative error", f"{100 * truth['gravity_median_rel_error']:.3f} %"],
            ["viscous friction, relative error per joint",
             ", ".join(f"{100 * e:.2f} %" if e is not None else "n/a" for e in truth["friction_rel_error"]["viscous"])],
            ["Coulomb friction, relative error per joint",
             ", ".join(f"{100 * e:.2f} %" if e is not None else "n/a" for e in truth["friction_rel_error"]["coulomb"])],
        ])
    base = rb.get("base_parameters")
    if base:
        lines += ["<details><summary>Base parameters (identified, standard deviation)</summary>", ""]
        lines += _table(["base parameter", "value", "std"],
                        [[n, v, s] for n, v, s in zip(base["names"], base["values"], base["std"])])
        lines += ["</details>", ""]
    lines += _image(out, "identification/prediction.png", "measured and predicted input")
    lines += _image(out, "identification/parameters.png", "relative standard deviations")
    return lines


def _synthesis(out: Path) -> list[str]:
    ctrl = _load_json(out / "controller.json")
    if ctrl is None:
        return ["## MFCS synthesis", "", "*(no controller.json: the step did not finish)*", ""]
    cert = ctrl.get("certificate", {})
    filt = ctrl.get("filter", {})
    lines = ["## MFCS synthesis", "",
             f"`f(s) = T/(s + T)` per joint chosen automatically (`--T auto`); certificate: "
             f"**{str(cert.get('verdict', '?')).upper()}**.", ""]
    T = filt.get("T", [])
    binding = filt.get("binding") or {}
    lines += _table(["joint", "T (1/s)", "binding constraint"],
                    [[n, T[i] if i < len(T) else None, binding.get(n) if isinstance(binding, dict) else None]
                     for i, n in enumerate(ctrl.get("joint_names", []))])
    disc = cert.get("discrete", {})
    if isinstance(disc, dict) and disc:
        keys = [k for k in ("stable", "spectral_radius", "Ms_mimo", "min_damping_ratio") if k in disc]
        if keys:
            lines += _table(["discrete-time check", "value"], [[k, disc[k]] for k in keys])
    for name in ("bode.png", "nyquist.png", "gershgorin.png"):
        lines += _image(out, f"synthesis/{name}", name)
    return lines


def _tracking(out: Path) -> list[str]:
    lines = ["## Tracking the paper's circle", ""]
    rows = []
    for label, file in (("with MFCS (auto T)", "track_mfcs.parquet"), ("without MFCS", "track_no_mfcs.parquet")):
        s = _track_summary(out / file)
        if s is None:
            rows.append([label] + ["-"] * 6)
            continue
        rows.append([label, s.get("Ip"), s.get("task_error_rms_m"), s.get("task_error_max_m"),
                     _fmt(s.get("input_peak_V"), 3), _fmt(s.get("chattering_V"), 3),
                     "diverged" if s.get("diverged") else ("saturated" if s.get("saturated") else "ok")])
    lines += _table(["run", "Ip (m^2)", "RMS task error (m)", "max task error (m)", "peak input (V)",
                     "chattering (V, rms 2nd difference)", "status"], rows)
    lines += ["The paper's values: " + ", ".join(f"{k}: {v:g}" for k, v in PAPER_IP.items()) +
              " (Ip as PAPER_NOTES section 4 defines it).", ""]
    for name in ("track_mfcs.png", "track_no_mfcs.png"):
        lines += _image(out, name, name)
    lines += ["Meshcat reviews (open offline in a browser): [with MFCS](review_mfcs.html), "
              "[without MFCS](review_no_mfcs.html)", ""]
    lines += _image(out, "review_mfcs.png", "review")
    return lines


def markdown_to_html(text: str, title: str) -> str:
    """The small Markdown subset the report uses (headers, tables, images, links, bold)."""
    body, table = [], []

    def inline(s: str) -> str:
        s = html.escape(s, quote=False)
        s = re.sub(r"!\[([^\]]*)\]\(([^)]+)\)", r'<img alt="\1" src="\2" style="max-width:100%">', s)
        s = re.sub(r"\[([^\]]+)\]\(([^)]+)\)", r'<a href="\2">\1</a>', s)
        s = re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", s)
        s = re.sub(r"`([^`]+)`", r"<code>\1</code>", s)
        return re.sub(r"\*([^*]+)\*", r"<i>\1</i>", s)

    def flush() -> None:
        if table:
            rows = [r for r in table if not set(r.replace("|", "").strip()) <= {"-", " "}]
            cells = [[c.strip() for c in r.strip().strip("|").split("|")] for r in rows]
            body.append("<table>" + "".join(
                "<tr>" + "".join(f"<{'th' if k == 0 else 'td'}>{inline(c)}</{'th' if k == 0 else 'td'}>"
                                 for c in row) + "</tr>" for k, row in enumerate(cells)) + "</table>")
            table.clear()

    for line in text.splitlines():
        if line.startswith("|"):
            table.append(line)
            continue
        flush()
        if line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            body.append(f"<h{level}>{inline(line.lstrip('#').strip())}</h{level}>")
        elif line.startswith("<details") or line.startswith("</details"):
            body.append(line)
        elif line.strip():
            body.append(f"<p>{inline(line)}</p>")
    flush()
    style = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;line-height:1.4}"
             "table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #ccc;padding:3px 8px}"
             "th{background:#f3f3f3}code{background:#f6f6f6}")
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{style}</style></head><body>" + "\n".join(body) + "</body></html>\n")


def write_run_report(out: Path, timings: list[tuple[str, float, int]], failed: str | None = None) -> Path:
    """Write ``out/report.md`` and ``out/report.html``; returns the HTML path."""
    lines = ["# Pipeline run on the paper's direct-drive arm", ""]
    if failed:
        lines += [f"**The run stopped at step '{failed}'**; the sections below show what earlier steps wrote.", ""]
    lines += _table(["step", "seconds", "exit status"], [[n, round(t, 1), rc] for n, t, rc in timings])
    lines += _identification(out) + _synthesis(out) + _tracking(out)
    text = "\n".join(lines) + "\n"
    write_text_atomic(out / "report.md", text, overwrite=True)
    return write_text_atomic(out / "report.html", markdown_to_html(text, "pipeline run"), overwrite=True)

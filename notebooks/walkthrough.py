# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.7
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # From a joint log to a certified MFCS controller: a walkthrough
#
# This notebook runs the pipeline on the paper's direct-drive arm with the same library
# calls as the command line (`pipeline.py simulate / identify / synthesize / track /
# review`). Run it top to bottom from the repository's `notebooks/` folder (or its root).
#
# 1. record (here: simulate) an identification log on the arm, 16 ms potentiometer angles;
# 2. identify the compact eq. 19 model and the physically consistent rigid-body model;
# 3. synthesize the MFCS controller with an automatic `f(s)` and read its certificate;
# 4. track the paper's circle with and without MFCS and compare `Ip`;
# 5. review the motion in Meshcat (an offline HTML page).

# %%
import sys
import tempfile
from pathlib import Path

ROOT = Path.cwd() if (Path.cwd() / "pipeline.py").exists() else Path.cwd().parent
sys.path.insert(0, str(ROOT))
import numpy as np  # noqa: E402

WORK = Path(tempfile.mkdtemp(prefix="walkthrough-"))
URDF = ROOT / "urdf" / "dd_arm.urdf"
print("outputs go to", WORK)

# %% [markdown]
# ## 1. An identification log
#
# The arm follows its designed excitation (`pipeline.py excite` made
# `urdf/dd_arm.excitation.json`) under a simple tracking controller, sampled every 16 ms
# through noisy, quantised potentiometers, with no velocity column: the paper's setting.
# A second, random motion is kept for validation.

# %%
from ident.log_files import write_log  # noqa: E402
from sim.simulate import SimulateRequest, simulate  # noqa: E402

train, _ = simulate(SimulateRequest(urdf=str(URDF), trajectory=str(ROOT / "urdf" / "dd_arm.excitation.json"),
                                    duration=60.0, rate=62.5, noise=True, velocity=False, seed=1))
held_out, _ = simulate(SimulateRequest(urdf=str(URDF), duration=30.0, rate=62.5, noise=True, velocity=False, seed=2))
write_log(train, WORK / "train.parquet")
write_log(held_out, WORK / "held_out.parquet")
print(train.n_samples, "samples;", "columns:", train.column_names())

# %% [markdown]
# ## 2. Identification
#
# `identify` conditions the log (zero-order-hold midpoints, zero-phase filtering, samples
# near standstill left out), fits eq. 19 per joint with CasADi, and the rigid-body model:
# base parameters by least squares, refined here by output error (the default `auto`
# method for angle-only logs at 16 ms: the model simulated over the held inputs, matched
# to the measured angles, with CasADi multiple shooting), then a physically consistent
# full set by IPOPT.

# %%
from ident.identify import IdentifyRequest, identify  # noqa: E402
from ident.model_file import write_model_file  # noqa: E402

result = identify(IdentifyRequest(logs=(str(WORK / "train.parquet"),), urdf=str(URDF),
                                  validate=str(WORK / "held_out.parquet")))
write_model_file(result.model_file, WORK / "model.json")
c = result.compact.model
print("eq. 19 inertia  (V s^2/rad):", np.round(c.inertia, 3), "  paper: [3.0, 2.5, 0.2]")
print("eq. 19 viscous  (V s/rad)  :", np.round(c.viscous, 3), "  paper: [15.5, 15.5, 20.0]")
print("eq. 19 Coulomb  (V)        :", np.round(c.coulomb, 3), "  paper: [0.2, 0.08, 0.35]")
print("verdict:", result.validation.verdict, result.validation.reasons)
print("held-out torque NRMSE per joint:", np.round(result.validation.nrmse, 4))
print("method:", result.model_file.source["method"], "-", result.model_file.source["method_reason"])
t = result.truth
print(f"against the truth: base parameters {t['base_median_rel_error_consistent']:.2%} (median; "
      f"least squares alone {t['base_median_rel_error_ls']:.2%}), "
      f"M(q) {t['mass_matrix_median_rel_error']:.2%}, g(q) {t['gravity_median_rel_error']:.2%}")

# %% [markdown]
# ## 3. MFCS synthesis and its certificate
#
# The nominal model is eq. 20, `Go = diag(1/(K s))` with `K` the identified viscous
# terms; `f(s) = T/(s + T)` per joint. `T = "auto"` takes the largest `T` for which the
# sampled loop (16 ms, zero-order hold, velocity differenced from the angles) stays stable
# with margin for every plant of the identified family, the input stays within its limit
# on the task and the noise gain stays bounded.

# %%
from control.controller_file import write_controller_file  # noqa: E402
from control.design import DesignRequest, synthesize  # noqa: E402
from ident.model_file import file_sha256  # noqa: E402

design = synthesize(result.model_file, DesignRequest(T="auto"))
write_controller_file(design, WORK / "controller.json", WORK / "model.json", file_sha256(WORK / "model.json"))
print("T per joint (1/s):", np.round(design.T, 2))
print("binding constraints:", design.binding)
print("certificate:", design.certificate()["verdict"])
print("sampled-loop spectral radius:", round(design.evaluation.spectral_radius, 4))

# %% [markdown]
# ## 4. Tracking the paper's circle
#
# A 10 cm circle in a vertical plane at 0.2 rad/s (one turn in 31.4 s), the outer loop of
# eq. 22 with `U = -0.8`, and the inner MFCS loop of eq. 23, against the rigid-body arm.

# %%
from control.track import TrackRequest, track  # noqa: E402

with_mfcs = track(TrackRequest(plant="urdf", controller=str(WORK / "controller.json"), noise=True))
without = track(TrackRequest(plant="urdf", no_mfcs=True, noise=True))
for name, run in (("with MFCS", with_mfcs), ("without MFCS", without)):
    print(f"{name:13s} Ip = {run.summary['Ip']:.3g} m^2")
print("the paper: without MFCS 0.1456, T = 3: 0.00285")
write_log(with_mfcs.log, WORK / "track_mfcs.parquet")

# %% [markdown]
# ## 5. Review in Meshcat
#
# The review page holds the arm's geometry, the logged motion as an animation, the
# desired path and the actual one coloured by its error. It opens offline in any browser.

# %%
from viz.review import load_review, write_review_html  # noqa: E402

review = load_review(WORK / "track_mfcs.parquet")
page = write_review_html(review, WORK / "review.html")
print("open", page, f"({page.stat().st_size / 1e6:.1f} MB)")

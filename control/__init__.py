"""MFCS synthesis: the paper's Model Feedback Control System, certified and exported.

One verb at the centre, :func:`synthesize` (model.json -> a certified :class:`Design`), and
the objects of the paper, one module each:

* ``mfcs`` -- eqs. 4-11: ``Gr``, ``Gd``, ``S``, ``Gn`` (``Gn + S = 1``), MIMO ``W``;
* ``robust`` -- Props. 1-4, Rosenbrock's dominance (Gershgorin bands, Nyquist counts);
* ``uncertainty`` -- the plant family from model.json (eq. 19 and the rigid-body ``M(q)``);
* ``discrete`` -- the sampled loop exactly (ZOH, differenced velocity, delay);
* ``design`` -- ``--T auto`` and the checks of a manual ``T``;
* ``tracking`` -- the arm's kinematics, the circle, eq. 22;
* ``runtime`` -- eq. 22 and eq. 23 as step functions; ``export_c`` -- the same in C;
* ``controller_file`` -- controller.json; ``plots`` -- Bode, Nyquist, Gershgorin bands.

This package is named ``control``: it hides the python-control library, which the project
does not use (README, "Layout").
"""

from control.controller_file import ControllerFile, read_controller_file, write_controller_file
from control.design import Design, DesignRequest, Evaluation, UnsafeDesign, evaluate_T, synthesize
from control.runtime import (MFCSController, MFCSParams, MFCSState, TaskParams, TaskState, mfcs_reset, mfcs_step,
                             task_reset, task_step)
from control.tracking import ArmKinematics, CircleTask, eq22_input, kinematics_from_robot

__all__ = [
    "ArmKinematics", "CircleTask", "ControllerFile", "Design", "DesignRequest", "Evaluation", "MFCSController",
    "MFCSParams", "MFCSState", "TaskParams", "TaskState", "UnsafeDesign", "eq22_input", "evaluate_T",
    "kinematics_from_robot", "mfcs_reset", "mfcs_step", "read_controller_file", "synthesize", "task_reset",
    "task_step", "write_controller_file",
]

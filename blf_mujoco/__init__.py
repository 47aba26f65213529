"""blf-mujoco: a MuJoCo testbed for constrained adaptive neural-network control of manipulators.

The controller is that of Wang, Sun, Pan & Yu, "Adaptive Neural Network Control for Constrained
Robot Manipulators" (ISNN 2017): backstepping with barrier Lyapunov functions on e1, e2, e3 and a
locally weighted NN that learns f(q, q') online. Equation numbers in docstrings are the paper's.

Layout (one module per concept):
    models        MJCF model registry (files in ``models/``), specs compiled for plant and nominal model
    plant         the MuJoCo plant wrapper (the only place that reads ground truth) and the
                  controller's own nominal model
    reference     reference trajectories with analytic derivatives
    constraints   box constraints in the sign rule g(x) <= 0, violation counts and margins
    approximators function approximators for f (the locally weighted NN of sect. 3.2)
    controllers   controllers behind one small interface and a registry (the BLF law of (6)-(19))
    scenario      strict TOML scenario loading and validation
    runner        the closed loop, recording and output files
    metrics       metrics computed from the recorded time series
    plots         the paper's Fig. 1 panels
    cli           the ``blf-mujoco`` command
"""

__version__ = "0.1.0"

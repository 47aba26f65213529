"""The shipped scenarios (data only): installed as the package ``blf_mujoco.scenarios``
(pyproject.toml, package-dir) and read through :mod:`blf_mujoco.shipped`; ``sweeps/``,
``benchmarks/`` and ``data/`` are data folders inside it."""

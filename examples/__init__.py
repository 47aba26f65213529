"""The examples of docs/extending.md (a controller, an approximator, an arm and a benchmark suite),
shipped in the wheel as the package ``blf_mujoco.examples``: ``importlib.resources.files(
"blf_mujoco.examples")`` is their folder. Each is loaded by its file path (``--plugin FILE``);
importing this package imports none of them."""

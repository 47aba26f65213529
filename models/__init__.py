"""The shipped MJCF arms (data only): installed as the package ``blf_mujoco.models`` (pyproject.toml,
package-dir) and read through :mod:`blf_mujoco.shipped`. One file per arm; ``blf_mujoco.arms``
registers them."""

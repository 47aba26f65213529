import sys

from blf_mujoco.cli import main

sys.exit(main())

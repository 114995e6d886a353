"""The flag block of a specialised kernel, one constant per row of granflow_dem.effects.TABLE.

granflow_dem.specialise writes this file for each flag set into the kernel's copy; this one
holds the MN01 scene's flags, for reading (tests/dem/test_specialise.py keeps it current).
"""

GRAVITY = True
CONTACT = True
FRICTION = True
ROTATION = True
BASE = True
WALL = False
LID = False
PERIODIC = True
ONSET = True
THREADS = False
SPARSE_FORCES = True
FUSED_BLOCK = 1024
CONTACT_STRESS = False

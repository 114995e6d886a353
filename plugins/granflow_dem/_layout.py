"""Indices into the parameter vector ``prm`` and the accumulator vector ``acc`` that the time
loop takes (one float array each, so the loop's signature does not change with the physics)."""

P_DT = 0  # time step, tau
P_L = 1  # periodic length in x, sigma
P_GX = 2  # gravity, x component (g sin theta)
P_GY = 3  # gravity, y component (-g cos theta)
P_KN = 4  # normal spring, m g / sigma
P_KT = 5  # tangential spring
P_MU = 6  # Coulomb friction coefficient
P_GN = 7  # damping coefficient: gamma_n = P_GN sqrt(m_eff) (per_pair) or P_GN m_eff (lammps)
P_GT = 8  # gamma_t / gamma_n
P_SKIN = 9  # Verlet skin, sigma
P_BX0 = 10  # x of base disk 0
P_BS = 11  # base spacing
P_BY = 12  # y of the base disks' centres
P_BR = 13  # base disk radius
P_BN = 14  # number of base disks
P_WY = 15  # flat wall height
P_LY = 16  # lid height
P_VMAX = 17  # a speed above this stops the run (not finite / runaway)
P_BAND = 18  # set by the loop each step: dt * max predicted speed (bounds the onset band)
P_BLOCK = 19  # velocity components per block of the kick-drift loops (even)
N_PARAMS = 20

A_DISSIPATED = 0  # cumulative dissipated energy
A_ELASTIC = 1  # elastic energy of the last force evaluation
A_CONTACTS = 2  # contacts in the last force evaluation
A_REBUILDS = 3  # neighbour-list rebuilds so far
A_BAD_PARTICLE = 4  # particle index behind a non-zero status
N_ACC = 5

# status codes returned by the time loop
OK = 0
NOT_FINITE = 1  # a speed is not finite or above P_VMAX
TOO_FAST = 2  # a particle moved more than half the skin in one step
BASE_SLOTS = 3  # more simultaneous base contacts than history slots
FAR_AWAY = 4  # a position too far out for the cell hash

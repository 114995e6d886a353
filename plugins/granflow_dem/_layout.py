"""What the kernels take and return: named tuples of arrays and of numbers, and status codes.

numba compiles a named tuple's fields as separate values (a field read is free), so the
kernels take the state as a few named tuples instead of two dozen positional arrays, and
return what they measured instead of writing it into an input.
"""

from __future__ import annotations

from collections import namedtuple

from granflow_dem.effects import PAIRS, STATE

#: the state arrays per particle (and per base slot) of granflow_dem.effects.STATE, every one
#: of them: an array a scene's flags leave out is an empty placeholder of its type
Arrays = namedtuple("Arrays", [a.name for a in STATE if a.rows != PAIRS], module=__name__)

#: the Verlet neighbour list (i < j, sorted by (i, j)) and its tangential springs (FRICTION)
Pairs = namedtuple("Pairs", ["i", "j", "xi"], module=__name__)

#: per-particle constants in slot order (fixed particles: inv_m = inv_I = 0)
Bodies = namedtuple(
    "Bodies", ["diameter", "radius", "mass", "inv_m", "inertia", "inv_I"], module=__name__
)

#: the contact law's numbers and options (kernel/contact.py), out of Params (contact.law_of):
#: the law, called once per contact, takes these and not every field of Params. (Not a field
#: of Params: numba's threaded loops cannot take a tuple inside a tuple.)
Law = namedtuple(
    "Law",
    [
        "k_n",  # normal spring, m g / sigma
        "k_t",  # tangential spring
        "mu",  # Coulomb friction coefficient
        "gamma_coef",  # gamma_n = gamma_coef sqrt(m_eff) (per_pair) or gamma_coef m_eff (LAMMPS)
        "gamma_t_ratio",  # gamma_t / gamma_n
        "clip",  # contact.clip_normal_force: F_n >= 0
        "lammps",  # damping_convention = "lammps": gamma_coef m_eff, friction capped with |F_n|
    ],
    module=__name__,
)

#: the scene's numbers, as the kernels read them
Params = namedtuple(
    "Params",
    [
        "n_flow",  # flowing particles (the first n_flow slots)
        "dt",  # time step, tau
        "length",  # periodic length in x, sigma
        "gx",  # gravity: g sin theta
        "gy",  # gravity: -g cos theta
        "k_n",  # normal spring, m g / sigma
        "k_t",  # tangential spring
        "mu",  # Coulomb friction coefficient
        "gamma_coef",  # gamma_n = gamma_coef sqrt(m_eff) (per_pair) or gamma_coef m_eff (LAMMPS)
        "gamma_t_ratio",  # gamma_t / gamma_n
        # two of the contact law's conventions: switches read in each contact, not compiled
        # flags (granflow_dem.effects), so that scenes differing in them share one kernel
        "clip_normal_force",
        "lammps_damping",
        "skin",  # Verlet skin, sigma
        "largest_radius",  # of any particle, flowing or fixed (the readings' bounds, pairs.py)
        "max_speed",  # a speed above this stops the run (not finite / runaway)
        "kick_block",  # velocity components per block of the kick-drift loops (even)
        "base_x0",  # x of base disk 0
        "base_spacing",
        "base_y",  # y of the base disks' centres
        "base_radius",
        "base_count",
        "wall_y",  # flat wall height
        "lid_y",  # lid height
        "layer_y_lo",  # CONTACT_STRESS: the profile's layer grid (granflow.stress.LayerGrid)
        "layer_width",
        "layer_count",  # its layers (more are measured where a contact reaches higher)
        # CONTACT_STRESS, integrated (Simulation.measure_contacts): the sums are added up at
        # every step whose count is a multiple of stress_every, the call's first step being
        # step stress_phase + 1 of that count; stress_every = 0 measures the last step of
        # each call alone, a snapshot
        "stress_every",
        "stress_phase",
    ],
    module=__name__,
)

#: one force evaluation: the dashpots' velocities are predicted ``pred`` ahead (dt/2 in a step,
#: 0 when priming the forces of the initial state), the springs grow over ``spring_dt`` (dt,
#: or 0), and ``band`` bounds dt |v_n| / 2 of every contact (the ONSET band's reach);
#: ``clock`` is the time loop's displacement clock now and ``due`` the reading from which a
#: list pair's reading is due, with half the onset band and a rounding slack (a boundary's
#: adds the other half: kernel/boundaries.py); inf: every pair and particle is read
Sample = namedtuple("Sample", ["pred", "spring_dt", "band", "clock", "due"], module=__name__)

#: the one-thread loop's readings of the displacement clock: for each list pair and each
#: flowing particle, the reading before which it cannot come within a screen (of a pair's
#: contact, of a boundary); -inf: due now (kernel/pairs.py, kernel/boundaries.py); and for
#: each, scratch of the same length for the indices of those due at a step (int64)
Readings = namedtuple(
    "Readings",
    ["pair_due", "pair_picked", "particle_due", "particle_picked"],
    module=__name__,
)

#: the force buffers of a step: the forces and torques of the current positions (the kick
#: and the predicted velocities read them) and the ones the force passes write, each with its
#: bit set of the particles whose force it holds (SPARSE_FORCES; see kernel/step.py); and the
#: contact sums the passes add to (CONTACT_STRESS, kernel/stress.py): ``sums``
#: (STRESS_WRITERS, layers, 6), or None for an evaluation that is not measured (every one
#: without the flag), and ``writer``, the row of ``sums`` this evaluation writes. The time loop
#: makes the two of them once, one per parity of the step (``even``, ``odd``), and whether a
#: buffer must be treated as dense is kept beside them (``dense[cur]``, ``dense[1 - cur]``).
Forces = namedtuple(
    "Forces",
    ["f_old", "tq_old", "f_new", "tq_new", "mark_old", "mark_new", "sums", "writer"],
    module=__name__,
)
#: the writers of the contact sums: a serial step's passes (or a threaded step's pairs between
#: its parts) write sums[0], part t of a threaded step sums[1 + t]; summed afterwards in this
#: order, so the sums never depend on the thread count
STRESS_WRITERS = 3
#: the contact sums measure at most this many layers above the grid's lower edge: a state
#: with a particle higher up stops the run (status LAYERS_FAR) rather than allocate for it
MAX_LAYERS = 1 << 16

#: a time loop call's workspace: flat views and per-component constants of the kick-drift
#: loops (kernel/kick.py), each block's results, and scratch
Work = namedtuple(
    "Work",
    [
        "v",  # the velocity components (2 n_total), their bits as int64, the positions'
        "v_bits",
        "x",
        "n_components",  # 2 n_flow: the flowing particles' components come first
        "inv_m",  # 1/m per component; one block's worth when ``uniform_mass``
        "uniform_mass",
        "gx",  # gravity's components (numbers: a tuple of them is no argument of a parfor)
        "gy",
        "block",  # components per block of the kick
        "n_blocks",
        "block_top",  # each block's result: the max of |v_k|'s bits
        "visit",  # the boundary pass's particles to visit (THREADS: a step's; else a build's)
        "listed_count",  # one int64: how many particles the build's boundary list holds
        "edge",  # PERIODIC: the particles near an edge of [0, L) (kernel/periodic.py)
    ],
    module=__name__,
)

#: the particles a one-thread boundary pass visits (kernel/admission.py): each listed
#: particle's bucket of gap at the list build, the particles grouped by bucket from ``starts``
#: (``fill``: the sort's scratch), a bit per admitted particle, the admitted ones in
#: increasing order, and ``count``: [how many are admitted, the next bucket to admit]
Admission = namedtuple(
    "Admission",
    ["bucket_of", "by_bucket", "starts", "fill", "bits", "order", "count"],
    module=__name__,
)

#: what a force evaluation found: elastic energy, contacts, energy dissipated
Tally = namedtuple("Tally", ["elastic", "contacts", "dissipated"], module=__name__)

#: the running totals of a simulation, in and out of the time loop: cumulative dissipated
#: energy, elastic energy and contacts of the last force evaluation, list rebuilds so far
Totals = namedtuple("Totals", ["dissipated", "elastic", "contacts", "rebuilds"], module=__name__)
NO_TOTALS = Totals(0.0, 0.0, 0, 0)

#: what the time loop returns: steps done, status (below), the particle behind a non-OK
#: status, the neighbour list (rebuilt inside), the totals, and the contact sums
#: (CONTACT_STRESS; else None): of its last step, or, integrated, the sums it was given with
#: every measured step of the call added
StepResult = namedtuple(
    "StepResult", ["done", "status", "bad", "pairs", "totals", "sums"], module=__name__
)

# status codes returned by the time loop
OK = 0
NOT_FINITE = 1  # a speed is not finite or above max_speed
TOO_FAST = 2  # a particle moved more than half the skin in one step
BASE_SLOTS = 3  # more simultaneous base contacts than history slots
FAR_AWAY = 4  # a position too far out for the cell hash
LAYERS_FAR = 5  # CONTACT_STRESS: a particle above kernel/stress.py's MAX_LAYERS layers

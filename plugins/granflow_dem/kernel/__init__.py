"""The DEM time loop, written once and specialised per flag set: the template package.

:mod:`granflow_dem.specialise` copies this package into the kernel cache with ``flags.py``
written from the scene's flags (granflow_dem.effects). numba freezes module globals as
compile-time constants, so every ``if FRICTION:`` is decided when that copy is compiled: the
machine code of a frictionless scene has no tangential code at all, not a per-pair test. Each
copy is a real package on disk, so ``cache=True`` keeps one compiled loop per flag set.
Never import this package itself: only its specialised copies.

Modules, from the inside out:

- ``contact``: the contact law of one contact (normal and tangential, dissipation);
- ``boundaries``: the regular base, the flat wall and the lid (contacts found from x, no list);
- ``pairs``: the disk-disk contacts of the Verlet list;
- ``kick``: the kick-drift loops, the speed bound, the force marks;
- ``step``: the time loop (``run_steps``: a kick pass, then a serial or a threaded step),
  ``rebuild``, and ``serial_step`` and ``zeroed_sums`` for the initial state's forces
  (granflow_dem.priming, in Python around them).

Integrator: velocity Verlet (kick-drift-kick, second order, symplectic for the conservative
forces). Dissipative forces need the velocity at the end of the step, which velocity Verlet
does not have yet; they use the second-order prediction v(t+dt) ~ v(t) + dt a(t), and the
tangential spring grows with the half-step (drift) velocity, the midpoint rule. Both keep the
scheme second order where the forces are smooth; where they jump or start (a contact's start
and end) the ONSET quadrature of ``contact.contact_law`` keeps it second order
(tests/dem/test_collisions.py and test_oblique.py measure the order against exact results and
an independent integration). docs/dem.md has the physics and the measurements.
"""

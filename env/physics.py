"""The physics of the blast puzzle: a fixed pool of circles in a walled box, under gravity.

Why it is built this way (speed and exact replay, see DESIGN.md's speed notes):

- The pool never changes. A popped item is not removed from the pymunk space; its body is
  teleported to its respawn position above the pile and given a new role by the game. Adding
  and removing bodies costs ~1.7 ms a move in Python; moving them with ``pymunk.batch`` ~5 µs.
- The broad phase is pymunk's spatial hash, which rebuilds its table every step by iterating a
  handle set that never changes; so collision order, and hence the solver's result, is a pure
  function of the positions.
- Every move starts from a *canonical* state: the contact cache (warm-start impulses) is
  purged by moving all bodies apart for ``PURGE_STEPS`` steps, then positions are written back
  with zero velocity. A move therefore depends only on the positions at its start, so a
  snapshot is just the positions (plus the game's arrays) and restoring it replays the game
  bit for bit, without ``Space.copy()`` (16.5 ms) or pickling.

Units: pixels and seconds, y pointing up, floor at y = 0, walls at x = 0 and x = width.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymunk
import pymunk.batch as pb

__all__ = ["FIDELITIES", "RADIUS", "Pile", "SettleSettings"]

RADIUS = 20.0  # px, every item is a circle of this radius
GRAVITY = 2000.0  # px/s^2
FRICTION = 1.0  # high friction locks piles, halving settle steps against 0.3
WALL = 2 * RADIUS  # px, half-thickness of the floor and side walls
PURGE_STEPS = 1  # collision_persistence = 1: one separated step empties the contact cache
_F = pb.BodyFields
_max, _min = np.maximum.reduce, np.minimum.reduce  # without ndarray.max's Python wrapper


@dataclass(frozen=True)
class SettleSettings:
    """How a move's physics is run until the pile is at rest.

    ``dt`` (s) per step, ``iterations`` of the contact solver, stop once every speed is below
    ``rest_speed`` (px/s) after at least ``min_steps``, never more than ``max_steps``
    (``rest_speed = 0``: no rest test, always ``max_steps``). ``overflow_steps``: then up to
    this many more steps while an item is more than one row (``2 R``) above the playfield's
    top and some speed is at least ``overflow_speed`` px/s (a coarse settle leaves falling
    columns hanging; without these steps a full board grows towers above its top, where no tap
    reaches).
    """

    dt: float
    iterations: int
    rest_speed: float
    min_steps: int
    max_steps: int
    overflow_steps: int = 0
    overflow_speed: float = 15.0


#: "full": the game as people see it. "planning": for tree search only, about a quarter of the
#: steps: 3 steps of 1/20 s with a coarser solver (3 iterations), no rest test, then up to 24
#: more while an item is over a row above the playfield's top and still moving (>= 40 px/s).
#: Bodies still falling at the cap stop where they are (every move starts from rest), so a
#: planner's board hangs a little looser than the real one; benchmarks/bench_env.py measures
#: how often the two agree. Before 2026-12-13 planning was 6 fixed steps of 1/30 s with 2
#: iterations: falling columns never caught up, and over 40 random moves the pile grew 8 rows
#: above the top on average (full fidelity: half a row below it; now half a row above); on a
#: full 5 x 5 board every target ended out of the taps' reach. (A kinematic drop without
#: physics was tried: without rolling, piles grow into loose towers; one with rolling cost
#: more in Python than the steps it saved.)
FIDELITIES: dict[str, SettleSettings] = {
    "full": SettleSettings(dt=1 / 30, iterations=5, rest_speed=15.0, min_steps=2, max_steps=90),
    "planning": SettleSettings(
        dt=1 / 20,
        iterations=3,
        rest_speed=0.0,
        min_steps=3,
        max_steps=3,
        overflow_steps=24,
        overflow_speed=40.0,
    ),
}
INITIAL = SettleSettings(dt=1 / 30, iterations=8, rest_speed=5.0, min_steps=5, max_steps=300)


def _direct_step(space: pymunk.Space):
    """``dt -> None`` stepping ``space`` by Chipmunk's own cpSpaceStep, skipping pymunk's
    Python bookkeeping (~9 µs a step) for adds and removes during a step, which this pool
    never does. Falls back to ``Space.step`` if pymunk's internals are not as expected."""
    try:
        from pymunk._chipmunk import lib

        raw, cp_step = space._space, lib.cpSpaceStep
    except (ImportError, AttributeError):  # pragma: no cover - another pymunk layout
        return space.step
    if getattr(space, "threaded", False):  # pragma: no cover - we never thread
        return space.step
    return lambda dt: cp_step(raw, dt)


def _body_writer(
    space: pymunk.Space, buf: pb.Buffer, fields: pb.BodyFields = _F.POSITION | _F.VELOCITY
):
    """``() -> None`` writing ``fields`` from ``buf`` to every body, through one reused cffi
    struct (``pymunk.batch.set_space_bodies`` builds it anew on every call)."""
    try:
        from pymunk._chipmunk import ffi, lib

        data = ffi.new("pmBatchedData *")
        data.fields = fields.value
        data.floatArray, data.intArray = buf._float_arr, buf._int_arr
        each, raw = lib.cpSpaceEachBody, space._space
        setter = ffi.addressof(lib, "pmSpaceBodySetIteratorFuncBatched")
        arr, total = buf._float_arr, buf._float_arr.num
    except (ImportError, AttributeError):  # pragma: no cover - another pymunk layout
        return lambda: pb.set_space_bodies(space, fields, buf)

    def write() -> None:
        arr.num = 0  # the setter walks the records from the start, as set_space_bodies does
        each(raw, setter, data)
        arr.num = total

    return write


class _BodyReader:
    """``() -> (k * n_records,) float64`` fields of all bodies (velocities, positions, or both
    as ``(x, y, vx, vy)`` per body), through one reused cffi struct and numpy view
    (pymunk.batch builds both anew on every call, ~15 µs; this ~3 µs). The view is
    overwritten by the next call: copy what you keep. Falls back to
    ``pymunk.batch.get_space_bodies`` if pymunk's internals differ."""

    def __init__(self, space: pymunk.Space, field: pb.BodyFields = _F.VELOCITY) -> None:
        self.space = space
        self.field = field
        self.buf = pb.Buffer()
        pb.get_space_bodies(space, field, self.buf)  # sizes the array once
        try:
            from pymunk._chipmunk import ffi, lib

            self._data = ffi.new("pmBatchedData *")
            self._data.fields = field.value
            self._data.floatArray = self.buf._float_arr
            self._data.intArray = self.buf._int_arr
            self._each, self._raw = lib.cpSpaceEachBody, space._space
            self._iter = ffi.addressof(lib, "pmSpaceBodyGetIteratorFuncBatched")
            self._arr = self.buf._float_arr
            n = self._arr.num
            self._view = np.frombuffer(ffi.buffer(self._arr.arr, 8 * n), dtype=np.float64)
            self.fast = True
        except (ImportError, AttributeError):  # pragma: no cover - another pymunk layout
            self.fast = False

    def __call__(self) -> np.ndarray:
        if self.fast:
            self._arr.num = 0
            self._each(self._raw, self._iter, self._data)
            return self._view
        self.buf.clear()  # pragma: no cover
        pb.get_space_bodies(self.space, self.field, self.buf)  # pragma: no cover
        return np.frombuffer(self.buf.float_buf(), dtype=np.float64)  # pragma: no cover


class Pile:
    """``n`` circle bodies of radius :data:`RADIUS` in a box ``width`` px wide.

    The side walls reach 4 box heights up so respawned items can wait above the playfield.
    Bodies have infinite moment (circles do not spin), so a body's state is its position
    and velocity; between moves every velocity is zero.
    """

    def __init__(self, n: int, width: float, height: float) -> None:
        self.n = n
        self.width = width
        self.height = height
        space = pymunk.Space()
        space.gravity = (0.0, -GRAVITY)
        space.damping = 0.2
        space.collision_persistence = 1
        # Spatial hash before any shape is added: its handle set then never changes.
        space.use_spatial_hash(2 * RADIUS, max(64, 8 * n))
        top = 4 * height + 4 * RADIUS
        t = WALL  # thick walls whose inner faces are the box, so fast falls cannot tunnel
        for a, b in (
            ((-t, -t), (width + t, -t)),
            ((-t, -t), (-t, top)),
            ((width + t, -t), (width + t, top)),
        ):
            wall = pymunk.Segment(space.static_body, a, b, t)
            wall.friction = FRICTION
            space.add(wall)
        for i in range(n):
            body = pymunk.Body(1.0, float("inf"))
            body.position = (RADIUS + (i % 8) * 3 * RADIUS, -1e4 - i * 4 * RADIUS)
            shape = pymunk.Circle(body, RADIUS)
            shape.friction = FRICTION
            space.add(body, shape)
        self.space = space
        self._iterations = space.iterations
        self._write = pb.Buffer()
        # Batch records come in native order: the dynamic bodies as added, then the static body
        # (it has shapes). One extra record keeps the static body where it is (origin, at rest).
        self._records = np.zeros((n + 1, 4))  # velocity columns and static record stay 0
        self._write.set_float_buf(self._records)
        self._set_bodies = _body_writer(space, self._write)
        # Far-away, pairwise separated parking spots for the contact purge, written as
        # positions only (the purge step's velocities do not matter: nothing touches there).
        self._far_records = np.zeros((n + 1, 2))  # the static body's record stays at 0
        self._far_records[:n, 0] = np.arange(n) * 4 * RADIUS + RADIUS
        self._far_records[:n, 1] = -1e5
        self._far_write = pb.Buffer()
        self._far_write.set_float_buf(self._far_records)
        self._park_bodies = _body_writer(space, self._far_write, _F.POSITION)
        self.steps_taken = 0  # physics steps of the last settle (benchmarks read it)
        self._upper_bounds = np.tile([width - RADIUS, np.inf], n)  # x capped, y not
        space.step(1 / 30)  # flushes pymunk's checks of newly added bodies
        self._step = _direct_step(space)
        self._velocities = _BodyReader(space, _F.VELOCITY)
        self._positions = _BodyReader(space, _F.POSITION)
        self._states = _BodyReader(space, _F.POSITION | _F.VELOCITY)

    def read_positions(self) -> np.ndarray:
        """Positions of all bodies, ``(n, 2)`` float64, a fresh array."""
        return self._positions().reshape(-1, 2)[: self.n].copy()

    def _put(self, positions: np.ndarray) -> None:
        """Write every body's position, at rest (velocities were zeroed in ``__init__``)."""
        self._records[: self.n, :2] = positions
        self._set_bodies()

    def set_canonical(self, positions: np.ndarray, dt: float) -> None:
        """Empty the contact cache, then place every body at ``positions`` at rest."""
        self._park_bodies()
        for _ in range(PURGE_STEPS):
            self._step(dt)
        self._put(positions)

    def settle(self, positions: np.ndarray, settings: SettleSettings) -> np.ndarray:
        """Start from ``positions`` at rest and step until at rest; return the new positions."""
        self.set_canonical(positions, settings.dt)
        space, step = self.space, self._step
        if settings.iterations != self._iterations:  # pymunk's setter costs a few µs
            space.iterations = self._iterations = settings.iterations
        limit = settings.rest_speed
        steps = 0
        while steps < settings.max_steps:
            step(settings.dt)
            steps += 1
            if steps >= settings.min_steps and limit > 0:
                v = self._velocities()
                if _max(v) < limit and _min(v) > -limit:
                    break
        extra = settings.overflow_steps
        if extra:
            top = self.height + 2 * RADIUS
            speed = settings.overflow_speed
            n = self.n
            while extra:
                # Positions and velocities in one pass over the bodies: (x, y, vx, vy) rows.
                state = self._states().reshape(-1, 4)
                if _max(state[:n, 1]) <= top:
                    break
                v = state[:, 2:]
                if _max(v, axis=None) < speed and _min(v, axis=None) > -speed:
                    break
                step(settings.dt)
                steps += 1
                extra -= 1
        self.steps_taken = steps
        pos = self.read_positions()
        # A body squeezed out of the box by a violent blast (never seen with thick walls,
        # kept as a guard) goes back inside; the next move's physics resolves any overlap.
        # minimum/maximum: np.clip's Python overhead, same values; on the flat (x, y, ...)
        # values against per-value bounds, two calls instead of three on strided columns.
        flat = pos.reshape(-1)
        np.minimum(np.maximum(flat, RADIUS, out=flat), self._upper_bounds, out=flat)
        return pos

    def step_only(self, steps: int, dt: float = 1 / 30) -> None:
        """Run ``steps`` physics steps with no rest test (the benchmark's pure-physics bound)."""
        for _ in range(steps):
            self._step(dt)

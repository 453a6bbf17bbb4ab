"""The pose space of a rig: axes, examples, solver settings, and the normalisation of pose coordinates.

Pose coordinates are normalised per axis (CONVENTIONS.md)::

    u_a = (value_a − default_a) / (max_a − min_a)

Distances are Euclidean in ``u``, and σ is measured in these units, so one σ means the same on a 150° elbow and a
−1..1 emotion axis. The rig-format parser (``viewer.io.rig_format``) builds these objects from ``extras.psd``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np

from viewer.core.kernels import KERNELS, lookup
from viewer.errors import PsdError

METHODS = ("rbf", "shepard")
#: The kernel widths the solve accepts, in normalised pose units. Below 1e-6 a Gaussian is exactly 0 between any two
#: examples the solve accepts (they are at least 1e-6 apart) and σ² underflows near 1e-154; above 1e6 every
#: kernel value is 1 to float64 precision over any pose space a file can hold (|u| ≤ EXAMPLE_LIMIT).
SIGMA_RANGE = (1e-6, 1e6)
#: The farthest an example pose may lie outside its axis range, in axis spans (normalised units): the squared
#: distances between examples then stay far from overflow, and an example a thousand ranges away is a typo.
EXAMPLE_LIMIT = 1e3
POLYNOMIAL_DEGREES = (-1, 0, 1)
#: What each polynomial degree is called in menus and messages (same order as :data:`POLYNOMIAL_DEGREES`).
POLYNOMIAL_NAMES = ("none", "constant", "linear")
#: The range of the viewer's sigma slider (logarithmic): widths worth dragging through, a few example spacings
#: either side of the bundled rigs' 0.35. Narrower than :data:`SIGMA_RANGE`, which is what the solve accepts.
SIGMA_SLIDER_RANGE = (0.02, 5.0)


#: The two components of a swing axis (docs/rig-format.md: ``x = s · b₁``, ``y = s · b₂``).
SWING_COMPONENTS = ("x", "y")


@dataclasses.dataclass(frozen=True)
class Axis:
    """One pose-space dimension.

    ``joint`` is a node index for a joint-driven axis, None for an abstract one. A **twist** axis (``swing`` None)
    is ``value`` degrees about ``rotation_axis`` in the joint's local frame, on top of its rest rotation. A **swing**
    axis is one component (``swing`` "x" or "y") of the swing part of the joint's local rotation about
    ``twist_axis`` (``viewer.core.posing.swing_basis``), in degrees; both components of a joint are axes of one
    driver.
    """

    name: str
    min: float
    max: float
    default: float
    joint: int | None = None
    rotation_axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    swing: str | None = None
    twist_axis: tuple[float, float, float] = (0.0, 1.0, 0.0)

    @property
    def span(self) -> float:
        return self.max - self.min

    @property
    def kind(self) -> str:
        """``"abstract"``, ``"twist"`` or ``"swing"``."""
        if self.joint is None:
            return "abstract"
        return "twist" if self.swing is None else "swing"


@dataclasses.dataclass(frozen=True)
class Helper:
    """A helper joint's local offset at an example: ``rotation`` a unit quaternion (x, y, z, w) applied after the
    joint's rotation, ``translation`` added to its translation (docs/rig-format.md)."""

    joint: int
    rotation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    translation: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class Example:
    """An example pose: its corrective is morph target ``target`` (of the rig's deformed geometry), or the sum of
    ``targets`` when it spans several meshes; ``pose`` names a subset of its driver's axes; ``helpers`` are helper
    joints' offsets at this pose."""

    name: str
    target: int
    pose: Mapping[str, float]
    targets: tuple[int, ...] = ()
    helpers: tuple[Helper, ...] = ()

    def __post_init__(self) -> None:
        if not self.targets:
            object.__setattr__(self, "targets", (int(self.target),))


@dataclasses.dataclass(frozen=True)
class SolverSettings:
    """How the correctives are interpolated (``extras.psd.solver``)."""

    method: str = "rbf"  # "rbf" | "shepard"
    kernel: str = "gaussian"
    sigma: float | str = 0.35  # a number in normalised units, or "auto" (leave-one-out cross-validation)
    smoothing: float = 0.0  # Tikhonov λ: (Ψ + λI) W = D
    polynomial: int = -1  # −1 none, 0 constant, 1 linear (augmented system)
    weighted: bool = False  # weighted PSD (per-vertex pose distance)
    power: float = 2.0  # Shepard exponent

    def replace(self, **overrides) -> "SolverSettings":
        """A copy with the given fields replaced (None values are ignored)."""
        return dataclasses.replace(self, **{k: v for k, v in overrides.items() if v is not None})

    def validate(self) -> "SolverSettings":
        """The one check of solver settings, wherever they come from (a file, the command line, the viewer).

        Returns ``self``; raises :class:`PsdError` whose ``field`` is ``("solver", NAME)``. The caller that knows
        where the settings came from names it (a JSON pointer, an option, a panel): :meth:`PsdError.located`.
        """
        def fail(name: str, message: str) -> PsdError:
            return PsdError(message, field=("solver", name))

        if self.method not in METHODS:
            raise fail("method", f"unknown method {self.method!r}, expected one of {', '.join(METHODS)}")
        lookup(self.kernel)  # the one unknown-kernel check (field solver.kernel)
        if isinstance(self.sigma, str):
            if self.sigma != "auto":
                raise fail("sigma", f"sigma {self.sigma!r}, expected a finite number > 0 or 'auto'")
        elif isinstance(self.sigma, bool) or not isinstance(self.sigma, (int, float, np.floating, np.integer)) \
                or not (math.isfinite(self.sigma) and self.sigma > 0):
            raise fail("sigma", f"sigma {self.sigma!r}, expected a finite number > 0 or 'auto'")
        elif KERNELS[self.kernel].shaped and not SIGMA_RANGE[0] <= self.sigma <= SIGMA_RANGE[1]:
            raise fail("sigma", f"sigma {self.sigma:g} is outside [{SIGMA_RANGE[0]:g}, {SIGMA_RANGE[1]:g}]: sigma is "
                                "in normalised pose units (an axis's range spans 1), and beyond these the "
                                f"{self.kernel} kernel is 0 or 1 everywhere between examples, or sigma² under- or "
                                "overflows; expected a width near the example spacing, or 'auto'")
        if isinstance(self.smoothing, bool) or not isinstance(self.smoothing, (int, float, np.floating, np.integer)) \
                or not (math.isfinite(self.smoothing) and self.smoothing >= 0):
            raise fail("smoothing", f"smoothing {self.smoothing!r}, expected a finite number >= 0")
        if isinstance(self.polynomial, bool) or self.polynomial not in POLYNOMIAL_DEGREES:
            raise fail("polynomial", f"polynomial degree {self.polynomial!r}, expected one of " + ", ".join(
                f"{d} ({n})" for d, n in zip(POLYNOMIAL_DEGREES, POLYNOMIAL_NAMES)))
        if not isinstance(self.weighted, (bool, np.bool_)):
            raise fail("weighted", f"weighted {self.weighted!r}, expected true or false")
        if isinstance(self.power, bool) or not isinstance(self.power, (int, float, np.floating, np.integer)) \
                or not (math.isfinite(self.power) and self.power > 0):
            raise fail("power", f"Shepard power {self.power!r}, expected a finite number > 0")
        return self

    def describe(self) -> str:
        if self.method == "shepard":
            return f"shepard (power {self.power:g})"
        sigma = self.sigma if isinstance(self.sigma, str) else f"{self.sigma:g}"
        width = f", sigma {sigma}" if KERNELS[self.kernel].shaped else ""  # linear, cubic, thin plate have none
        text = f"rbf {self.kernel}{width}, smoothing {self.smoothing:g}, polynomial {self.polynomial}"
        return text + (", weighted" if self.weighted else "")


#: The solver settings by name, in order: ``extras.psd.solver``'s keys, the command line's solver options and a
#: ``psd check`` manifest's ``solver`` table all take exactly these.
SOLVER_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(SolverSettings))


@dataclasses.dataclass(frozen=True)
class Driver:
    """One pose space of a rig: its axes, its examples (whose poses name only its axes) and its solver. A rig's
    correctives are the sum of its drivers'; each is a function of its own axes only."""

    name: str
    axes: tuple[Axis, ...]
    examples: tuple[Example, ...]
    solver: SolverSettings = SolverSettings()


#: The name of the one driver a version-1 pose space is.
DEFAULT_DRIVER = "pose"


@dataclasses.dataclass(frozen=True)
class PoseSpace:
    """Axes, examples and solver of a rig, in drivers.

    ``axes`` and ``examples`` are every driver's, in driver order; ``solver`` is the first driver's. Built from
    ``(mesh_node, axes, examples, solver)`` it is one driver (:data:`DEFAULT_DRIVER`) on one mesh, as version 1 of
    the rig format; :meth:`from_drivers` builds the general case. ``meshes`` are the deformed mesh nodes (the first
    is ``mesh_node``).
    """

    mesh_node: int
    axes: tuple[Axis, ...]
    examples: tuple[Example, ...]
    solver: SolverSettings = SolverSettings()
    drivers: tuple[Driver, ...] = ()
    meshes: tuple[int, ...] = ()
    version: int = 1

    def __post_init__(self) -> None:
        if not self.drivers:
            object.__setattr__(self, "drivers", (Driver(DEFAULT_DRIVER, tuple(self.axes), tuple(self.examples),
                                                        self.solver),))
        if not self.meshes:
            object.__setattr__(self, "meshes", (int(self.mesh_node),))

    @classmethod
    def from_drivers(cls, meshes, drivers, *, version: int = 2) -> "PoseSpace":
        """The pose space of ``drivers`` (a sequence of :class:`Driver`) on the mesh nodes ``meshes``."""
        drivers = tuple(drivers)
        axes = tuple(a for d in drivers for a in d.axes)
        examples = tuple(e for d in drivers for e in d.examples)
        solver = drivers[0].solver if drivers else SolverSettings()
        return cls(int(meshes[0]), axes, examples, solver, drivers, tuple(int(m) for m in meshes), version)

    # ----------------------------------------------------------------- drivers
    def driver(self, name: str) -> Driver:
        for d in self.drivers:
            if d.name == name:
                return d
        raise PsdError(f"unknown driver {name!r}; the rig has {', '.join(d.name for d in self.drivers) or 'none'}",
                       field=("drivers",))

    def driver_space(self, index: int) -> "PoseSpace":
        """Driver ``index`` as a pose space of its own (one driver), on the same meshes: what is solved."""
        d = self.drivers[index]
        return PoseSpace(self.mesh_node, d.axes, d.examples, d.solver, (d,), self.meshes, self.version)

    def driver_of_axis(self, name: str) -> int:
        """The index of the driver axis ``name`` belongs to."""
        self.axis(name)
        return next(k for k, d in enumerate(self.drivers) if any(a.name == name for a in d.axes))

    def driver_axes(self, index: int) -> np.ndarray:
        """Positions of driver ``index``'s axes in :attr:`axes` (and in :meth:`normalise`'s result), ``(A_d,) int``."""
        start = sum(len(d.axes) for d in self.drivers[:index])
        return np.arange(start, start + len(self.drivers[index].axes))

    def with_solvers(self, solvers) -> "PoseSpace":
        """The same pose space with each driver's solver replaced (a sequence, one per driver)."""
        drivers = tuple(dataclasses.replace(d, solver=s) for d, s in zip(self.drivers, solvers))
        return PoseSpace.from_drivers(self.meshes, drivers, version=self.version)

    @property
    def axis_names(self) -> list[str]:
        return [a.name for a in self.axes]

    def axis(self, name: str) -> Axis:
        for a in self.axes:
            if a.name == name:
                return a
        raise PsdError(f"unknown pose axis {name!r}; the rig has {', '.join(self.axis_names) or 'no axes'}")

    def default_pose(self) -> dict[str, float]:
        return {a.name: a.default for a in self.axes}

    def complete(self, pose: Mapping[str, float] | None) -> dict[str, float]:
        """Fill the axes ``pose`` does not name with their defaults; reject unknown names and non-finite values."""
        full = self.default_pose()
        for name, value in (pose or {}).items():
            self.axis(name)
            value = float(value)
            if not np.isfinite(value):
                raise PsdError(f"pose value for axis {name!r} is {value}, expected a finite number")
            full[name] = value
        return full

    def normalise(self, pose: Mapping[str, float] | None) -> np.ndarray:
        """Normalised coordinates ``u`` of a (partial) pose.

        Returns
        -------
        (A,) float64
        """
        full = self.complete(pose)
        return np.array([(full[a.name] - a.default) / a.span for a in self.axes], dtype=np.float64)

    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """The axis ranges in normalised units, ``(lo, hi)`` each ``(A,) float64``."""
        lo = np.array([(a.min - a.default) / a.span for a in self.axes], dtype=np.float64)
        hi = np.array([(a.max - a.default) / a.span for a in self.axes], dtype=np.float64)
        return lo, hi

    def outside(self, pose: Mapping[str, float] | None) -> list[tuple[Axis, float]]:
        """The axes whose value in ``pose`` lies outside their range, with the value."""
        return [(self.axis(name), float(v)) for name, v in (pose or {}).items()
                if not self.axis(name).min <= float(v) <= self.axis(name).max]

    def clamp(self, pose: Mapping[str, float] | None) -> dict[str, float]:
        """``pose`` with each value clamped into its axis range (``--clamp``)."""
        return {name: float(min(max(float(v), self.axis(name).min), self.axis(name).max))
                for name, v in (pose or {}).items()}

    def denormalise(self, u: np.ndarray) -> dict[str, float]:
        """Inverse of :meth:`normalise`."""
        return {a.name: float(a.default + ui * a.span) for a, ui in zip(self.axes, np.asarray(u, dtype=float))}

    def example_centers(self) -> np.ndarray:
        """Normalised poses of the examples, ``(N, A) float64`` in example order."""
        if not self.examples:
            return np.zeros((0, len(self.axes)))
        return np.stack([self.normalise(e.pose) for e in self.examples])

"""What a controller is, for the bench: a declaration, registered through a Python entry point.

A controller, built in or a user's, is a :class:`ControllerSpec`: its node name, its parameter
schema, the signals it reads (each with a lag in samples), the command signal it publishes, a
factory for its core, and optionally a compiled step and a design hook.  The bench, the graph
runner and the direct loop learn of it from this declaration alone (ros2_control's controller
plugins are the model: the manager loads a controller by name and switches it; nobody edits the
manager).

Registering one (in the plugin package's ``pyproject.toml``)::

    [project.entry-points."hdd_bench.controllers"]
    my_ff = "my_package.plugin:CONTROLLER"

The core (no rclpy) is any object with

- ``step(*inputs) -> float``: the command of this sample [V at the DAC input], from the declared
  inputs in declaration order [SI units of each signal];
- optionally ``kernel`` and a module-level compiled ``kernel_step(kernel, k, *inputs) -> float``
  (numba, e.g. ``hdd_common.jit.njit``): the direct mode then inlines it into its fused loop;
- optionally ``precompile()``, ``failure_reason(k) -> str`` (why the command of sample k was not finite),
  and, for a controller with ``snapshots``, ``snapshot() -> ndarray`` and ``snapshot_every`` [samples].

A non-finite command, or an exception from ``step`` or ``kernel_step``, fails the run with the
controller's name, the reason and the sample's time, in every mode (:func:`fault_text`:
``<controller>: raised ValueError: ... (t=0.002000 s)``); the bag keeps every sample before it.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

from .params import Schema


@dataclass(frozen=True)
class Input:
    """One signal a block reads: ``signal`` of sample ``k - lag``.

    Parameters
    ----------
    signal : str
        A signal of the topic table (:data:`hdd_common.wiring.SIGNALS`), e.g. ``pes_adc``,
        ``base_accel_meas``, or another controller's command such as ``u_servo``.
    lag : int
        Samples of delay; 0 is this sample.  Signals computed after the commands of a sample (the
        commands themselves, the DAC output) can only be read with a lag of at least 1.
    """

    signal: str
    lag: int = 0


@dataclass(frozen=True)
class ControllerSpec:
    """The declaration of one controller.

    Parameters
    ----------
    name : str
        Node name and parameter namespace (``servo``, ``iir_ff``, ``my_ff``); its command goes out
        on ``/<name>/command``.
    description : str
        One line, for ``hdd-bench controllers`` and the docs.
    schema : Schema
        Its parameters (name, type, default, unit, range, description), with a ``sample_time_s``
        parameter, which the bench sets to the base period.
    inputs : tuple of Input
        What ``step`` takes, in order.
    command : str
        The name of its command signal [V], e.g. ``u_iir`` (unique across controllers).
    make_core : callable
        ``params -> core`` from the validated parameters (after ``design``).
    kernel_step : callable, optional
        The compiled ``kernel_step(core.kernel, k, *inputs) -> float``; without one the direct mode
        runs the run per sample in Python (slower, same floats if ``step`` calls the same arithmetic).
    design : callable, optional
        ``design(ctx)`` fills parameters the bench designs from the run's drive before it starts
        (``ctx`` is a :class:`DesignContext`); it raises :class:`ConfigError` on a bad combination.
    in_loop : bool
        Its command feeds back through the PES (the servo, an observer): the bench then checks the
        linearized loop with it for stability before the run.
    required : bool
        Every run needs it (the servo).
    snapshots : bool
        It publishes a state array (``core.snapshot()``) on ``/<name>/weights`` every
        ``core.snapshot_every`` samples and at the last one (the FxLMS weights).
    kernel_snapshot : callable, optional
        With ``snapshots`` and ``kernel_step``: the compiled ``kernel_snapshot(core.kernel) -> array``.
    external : bool
        A node the user starts (no core here): the bench sets its parameters and drives its
        lifecycle in a ``processes`` run; ``make_core`` is unused.
    linear_model : callable, optional
        ``linear_model(params) -> {input signal: transfer}``: the command's linear response to each
        declared input *as ``step`` gets it* (the bench adds the input's lag), at the parameter
        values the run uses (after ``design``).  A transfer is a discrete python-control
        ``TransferFunction`` or ``StateSpace``, a ``(b, a)`` pair of coefficient arrays in
        ascending powers of z^-1 (``scipy.signal.lfilter``'s convention), or a number (a static
        gain) [command V per unit of the input].  An input left out contributes nothing.  With a
        model the controller gets the loop analysis (``hdd-bench loop --controllers``) and the
        stability check from the closed loop's poles; a core that changes with time (an adapting
        FxLMS) declares the model of its present state.
    """

    name: str
    description: str
    schema: Schema
    inputs: tuple[Input, ...]
    command: str
    make_core: Callable[[dict], Any] | None = None
    kernel_step: Callable | None = None
    design: Callable[["DesignContext"], None] | None = None
    in_loop: bool = False
    required: bool = False
    snapshots: bool = False
    kernel_snapshot: Callable | None = None
    external: bool = False
    linear_model: Callable[[dict], dict] | None = None
    source: str = field(default="", compare=False)    # where it was declared (filled by the registry)
    # ``module:ATTR`` that loads this declaration in another process (the entry point's value)
    locator: str = field(default="", compare=False)

    @property
    def command_topic(self) -> str:
        return f"/{self.name}/command"

    @property
    def weights_topic(self) -> str:
        return f"/{self.name}/weights"

    @property
    def compiled(self) -> bool:
        return self.kernel_step is not None


class DesignContext:
    """What a controller's ``design`` hook gets from the bench (implemented in ``hdd_bench``).

    Attributes
    ----------
    params : dict
        ``{node: {parameter: value}}`` of the run, validated; the hook updates its own node's entry.
    controllers : tuple of str
        The run's active controllers.
    run_id, profile : str
    """

    params: dict
    controllers: tuple
    run_id: str
    profile: str

    def defer(self, controller: str, what: str) -> None:
        """Say that ``controller``'s parameters are completed just before the run (``what``: e.g.
        the weights of a campaign run that has not run yet); its core is checked then."""
        raise NotImplementedError

    def loop_controllers(self) -> tuple:
        """The run's controllers whose commands feed back through the PES (``in_loop``)."""
        raise NotImplementedError

    def load_weights(self, ref: str):
        """A bag's (or a campaign run's) final snapshot array, or None when ``ref`` is a campaign run
        that has not run yet (the campaign loads it just before the run)."""
        raise NotImplementedError

    def closed_loop_impulse(self, controllers, update_every: int, length_s: float):
        """The PES [m] answer to a 1 V pulse held ``update_every`` samples at the DAC input, every
        ``update_every`` samples, of the linearized loop closed by ``controllers`` (eq. 3.2's
        G_out as an impulse response [m/V])."""
        raise NotImplementedError

    def pilot(self, controllers, seconds: float) -> dict:
        """A short run of the run's profile with ``controllers`` only, no bag: ``{signal: array}``."""
        raise NotImplementedError


def failure_reason(core, k: int, value: float | None = None) -> str:
    """Why a controller's command of sample ``k`` was unusable, in its own words when it has some
    (``core.failure_reason(k)``; if that raises too, the bench's words and what it raised)."""
    default = f"command {value!r} is not a finite number"
    explain = getattr(core, "failure_reason", None)
    if explain is None:
        return default
    try:
        return str(explain(k))
    except Exception as exc:      # a plugin's bug in its explanation must not hide the fault itself
        return f"{default} (its failure_reason raised {type(exc).__name__}: {exc})"


def raised_reason(exc: BaseException) -> str:
    """The reason of a step that raised ``exc``: ``raised <Error>: <message>``."""
    return f"raised {type(exc).__name__}: {exc}"


def fault_text(controller: str, reason: str, t_s: float) -> str:
    """A controller's fault as every mode words it: ``<controller>: <reason> (t=<t_s> s)``, ``t_s``
    the simulated time of the sample that failed [s]; a run's status is ``failed: `` and this."""
    return f"{controller}: {reason} (t={t_s:.6f} s)"

"""Typed exceptions shared by every formca layer, and the exit code each maps to.

Library code raises these; only the CLI turns them into one stderr line and an exit code.
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_FAILED = 1  # run finished, but a safety or mission requirement failed / no path
EXIT_BAD_INPUT = 2


class FormcaError(Exception):
    """Base class; ``exit_code`` is what the CLI returns for it."""

    exit_code = EXIT_FAILED


class InputError(FormcaError, ValueError):
    """Bad user input: names the file, the key path inside it, and what is wrong.

    ``str(err)`` is the single line the CLI prints, e.g.
    ``maps/x.yaml: obstacles[2].circle.radius: must be > 0, got -1``.
    """

    exit_code = EXIT_BAD_INPUT

    def __init__(self, file: str, key_path: str, message: str) -> None:
        self.file = str(file)
        self.key_path = key_path
        self.message = message
        super().__init__(str(self))

    def __str__(self) -> str:
        where = f"{self.file}: {self.key_path}" if self.key_path else self.file
        return f"{where}: {self.message}"

    def __reduce__(self):  # picklable, so it crosses process pools intact
        return (type(self), (self.file, self.key_path, self.message))


class PlanningError(FormcaError):
    """No feasible route or schedule exists (exit code 1).

    ``where`` : optional (x, y) [m] of the place that blocked planning; ``route`` : optional
    ((x, y), ...) [m], the route found before it did. ``formca plan --plot`` draws both; the
    message is the one line the CLI prints.
    """

    exit_code = EXIT_FAILED

    def __init__(self, message: str = "", *, where: tuple[float, float] | None = None,
                 route: tuple[tuple[float, float], ...] | None = None) -> None:
        super().__init__(message)
        self.where = where
        self.route = route

    def __reduce__(self):  # picklable with its place
        return (_planning_error, (str(self), self.where, self.route))


def _planning_error(message: str, where: tuple[float, float] | None,
                    route: tuple[tuple[float, float], ...] | None = None) -> PlanningError:
    return PlanningError(message, where=where, route=route)


class SafetyError(FormcaError):
    """A run finished with a safety or mission requirement violated (exit code 1)."""

    exit_code = EXIT_FAILED

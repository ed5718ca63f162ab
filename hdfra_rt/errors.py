"""Errors a user can act on. The CLI prints them as one line and exits non-zero."""


class UserError(Exception):
    """A problem with the user's input (config, option, file, device).

    Printed as ``error: <message>`` with exit code 2; no traceback unless --debug.
    """

    exit_code = 2


class ConfigError(UserError):
    """A configuration value is missing, mistyped, out of bounds or unknown.

    The message always names the key and the file (or the --set option).
    """

    def __init__(self, source: str, key: str, problem: str):
        self.source = source
        self.key = key
        self.problem = problem
        super().__init__(f"{source}: {key}: {problem}")

    def __reduce__(self):
        # picklable (worker processes of a sweep hand it back to their parent)
        return type(self), (self.source, self.key, self.problem)


class DeviceError(UserError):
    """A bus or device cannot be opened or used (missing interface, no permission)."""


class NotReadyError(DeviceError):
    """A peer that did not start within its timeout: the plant simulator's controller
    that never sent SYNC (``hdfra-hil plant --start-timeout``). Exit code 3, not 2: the
    plant's input is right and a later attempt, once the controller runs, succeeds.
    Devices that never booted are a DeviceError/CommissioningError (exit 2, issue 14)."""

    exit_code = 3

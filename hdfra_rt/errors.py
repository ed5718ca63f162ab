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
    """A device or peer did not answer within its timeout (nodes that did not boot, a
    controller that never sent SYNC). Exit code 3, not 2: the input may be right and a
    later attempt may succeed, so the systemd unit restarts on it (docs/deploy.md)."""

    exit_code = 3

"""Exceptions shared by the core models."""


class ConfigError(ValueError):
    """A configuration or input value is invalid.

    Attributes:
        field: Dotted name of the offending field (e.g. ``"leg.body_mass_kg"``).
        reason: Human-readable reason.
    """

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


class CommandError(ValueError):
    """A drive command or setpoint trajectory cannot be applied (shape, order, values)."""


class DeviceError(RuntimeError):
    """A device cannot be reached or answers in a way the driver cannot use."""


class CalibrationReadError(DeviceError):
    """A sensor's calibration could not be read (no answer, HTTP error, unreadable page).

    Attributes:
        source: Where it was read from (e.g. ``"http://192.168.1.1:80/netftapi2.xml"``).
        reason: Human-readable reason.
    """

    def __init__(self, source: str, reason: str) -> None:
        super().__init__(f"{source}: {reason}")
        self.source = source
        self.reason = reason


class CalibrationMismatchError(ConfigError):
    """A configured sensor value differs from what the sensor itself reports.

    A :class:`ConfigError` (``field`` = the configured parameter): the configuration is wrong
    for the device it talks to, and the driver refuses to run with it.
    """

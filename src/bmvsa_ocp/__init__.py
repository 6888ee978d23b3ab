"""bmvsa-ocp: optimal control of a cable-driven joint driven by two biphasic-media VSAs."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("bmvsa-ocp")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

from bmvsa_ocp.params import JointParameters, Limits, parameter_set

__all__ = ["JointParameters", "Limits", "__version__", "parameter_set"]

"""The host lab: network-namespace hosts for tests and benchmarks (see ``deploy.lab.hosts``)."""

from deploy.lab.hosts import Host, Lab, LabError, unavailable

__all__ = ["Host", "Lab", "LabError", "unavailable"]

"""rtdst.lab.network — a lab at the other end of a socket: OpenFresco's SimApp protocol
(design §11).

- :mod:`~rtdst.lab.network.simapp` — the wire format (ID message, actions, layout).
- :mod:`~rtdst.lab.network.channels` — the channel map with units (``[test.network]``).
- :class:`NetworkLab` — the numerical side's lab (``[test] lab = "network"``).
- :class:`LabServer` — the lab side (``rtdst lab serve``): predictor–corrector, watchdog.
"""

from rtdst.lab.network.channels import ChannelMap
from rtdst.lab.network.client import NetworkLab
from rtdst.lab.network.link import Address, LinkLost, LinkReset
from rtdst.lab.network.server import LabServer, ServeOptions, SessionSummary
from rtdst.lab.network.simapp import Action, HandshakeMismatch, ProtocolError, Sizes

__all__ = [
    "Action",
    "Address",
    "ChannelMap",
    "HandshakeMismatch",
    "LabServer",
    "LinkLost",
    "LinkReset",
    "NetworkLab",
    "ProtocolError",
    "ServeOptions",
    "SessionSummary",
    "Sizes",
]

"""The drives' object dictionaries as EDS files (CiA 306): the one shipped for the emulated drive,
a real drive's given by its own EDS, and the check that the link can run on it.

``SHIPPED`` (``cia402_cst_drive.eds`` beside this module) is ``hal.can.link.cia402_dictionary``
exported by canopen (``write_shipped``; ``tests/test_can_eds.py`` checks that the file and the
dictionary in code agree object by object, and that canopen loads it back).  The PDO COB-IDs are
written relative to the node id (``$NODEID+0x200``), so one file serves every node.

``load_checked(path, node_id)`` reads a drive's EDS for ``canopen.RemoteNode`` and refuses it,
with the full list, unless every object the link reads, writes or maps (``REQUIRED``) is there
with the data type, access and PDO mapping the link needs.  ``REQUIRED`` is written out here from
what ``CanOpenLink.open`` and the cycle use, not derived from the dictionary in code, so it is a
check of that dictionary too.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import canopen
from canopen import objectdictionary as odict

SHIPPED = Path(__file__).with_name("cia402_cst_drive.eds")

TYPE_NAMES = {
    odict.UNSIGNED8: "UNSIGNED8",
    odict.UNSIGNED16: "UNSIGNED16",
    odict.UNSIGNED32: "UNSIGNED32",
    odict.INTEGER8: "INTEGER8",
    odict.INTEGER16: "INTEGER16",
    odict.INTEGER32: "INTEGER32",
}


class EdsError(ValueError):
    """An EDS that cannot be read, or that lacks what the link needs (the message lists it)."""


@dataclass(frozen=True)
class Needed:
    """One object the link uses: where, what type, how (``r`` read, ``w`` written, ``rw``), and
    whether it is mapped into the RPDO (``rx``) or TPDO (``tx``)."""

    index: int
    sub: int
    name: str
    data_type: int
    access: str
    mapped: str = ""


REQUIRED: tuple[Needed, ...] = (
    Needed(0x1000, 0, "Device type", odict.UNSIGNED32, "r"),
    Needed(0x1006, 0, "Communication cycle period", odict.UNSIGNED32, "w"),
    Needed(0x1016, 1, "Consumer heartbeat time 1", odict.UNSIGNED32, "w"),
    Needed(0x1017, 0, "Producer heartbeat time", odict.UNSIGNED16, "w"),
    Needed(0x1400, 1, "RPDO 1 COB-ID", odict.UNSIGNED32, "rw"),
    Needed(0x1400, 2, "RPDO 1 transmission type", odict.UNSIGNED8, "rw"),
    Needed(0x1600, 0, "RPDO 1 number of mapped objects", odict.UNSIGNED8, "rw"),
    Needed(0x1600, 1, "RPDO 1 mapped object 1", odict.UNSIGNED32, "rw"),
    Needed(0x1600, 2, "RPDO 1 mapped object 2", odict.UNSIGNED32, "rw"),
    Needed(0x1800, 1, "TPDO 1 COB-ID", odict.UNSIGNED32, "rw"),
    Needed(0x1800, 2, "TPDO 1 transmission type", odict.UNSIGNED8, "rw"),
    Needed(0x1A00, 0, "TPDO 1 number of mapped objects", odict.UNSIGNED8, "rw"),
    Needed(0x1A00, 1, "TPDO 1 mapped object 1", odict.UNSIGNED32, "rw"),
    Needed(0x1A00, 2, "TPDO 1 mapped object 2", odict.UNSIGNED32, "rw"),
    Needed(0x6040, 0, "Controlword", odict.UNSIGNED16, "w", "rx"),
    Needed(0x6041, 0, "Statusword", odict.UNSIGNED16, "r", "tx"),
    Needed(0x6060, 0, "Modes of operation", odict.INTEGER8, "w"),
    Needed(0x6061, 0, "Modes of operation display", odict.INTEGER8, "r"),
    Needed(0x6064, 0, "Position actual value", odict.INTEGER32, "r", "tx"),
    Needed(0x6071, 0, "Target torque", odict.INTEGER16, "w", "rx"),
    Needed(0x6076, 0, "Motor rated torque", odict.UNSIGNED32, "r"),
)
#: A link in cyclic synchronous position (``CanLinkConfig.mode="csp"``) maps the target position
#: into the RPDO instead of the target torque.
REQUIRED_CSP: tuple[Needed, ...] = tuple(n for n in REQUIRED if n.index != 0x6071) + (
    Needed(0x607A, 0, "Target position", odict.INTEGER32, "w", "rx"),
)
MODE_CSP = 8  # hal.can.link.MODE_CSP (the link imports this module)

# the emulated drive is on python-can's virtual bus, which carries any rate; these are the rates
# the shipped file declares (the link budget is computed at the one the bus runs at)
EMULATED_BITRATES = (125_000, 250_000, 500_000, 1_000_000)

# the PDO COB-IDs, relative to the node id in the shipped file: (index, sub) -> function code
RELATIVE_COB_IDS = {(0x1400, 1): 0x200, (0x1800, 1): 0x180}


def _entry(od: odict.ObjectDictionary, index: int, sub: int) -> odict.ODVariable | None:
    if index not in od:
        return None
    obj = od[index]
    if isinstance(obj, odict.ODVariable):
        return obj if sub == 0 else None
    return obj[sub] if sub in obj else None


def problems(od: odict.ObjectDictionary, mode: int = 10) -> list[str]:
    """What ``od`` lacks or describes otherwise than the link needs in ``mode`` (0x6060: 10 CST,
    8 CSP); empty when it can run."""
    out = []
    for n in REQUIRED_CSP if mode == MODE_CSP else REQUIRED:
        where = f"0x{n.index:04X}" + (f"sub{n.sub}" if n.sub or 0x1400 <= n.index < 0x2000 else "")
        var = _entry(od, n.index, n.sub)
        if var is None:
            out.append(f"{where} {n.name}: missing")
            continue
        if var.data_type != n.data_type:
            got = TYPE_NAMES.get(var.data_type or 0, f"type 0x{var.data_type or 0:04X}")
            out.append(f"{where} {n.name}: {got}, the link needs {TYPE_NAMES[n.data_type]}")
        if "r" in n.access and not var.readable:
            out.append(f"{where} {n.name}: access {var.access_type!r}, the link reads it")
        if "w" in n.access and not var.writable:
            out.append(f"{where} {n.name}: access {var.access_type!r}, the link writes it")
        if n.mapped and not var.pdo_mappable:
            pdo = "RPDO" if n.mapped == "rx" else "TPDO"
            out.append(f"{where} {n.name}: not PDO-mappable, the link maps it into {pdo} 1")
    return out


def load_checked(path: str | Path, node_id: int, mode: int = 10) -> odict.ObjectDictionary:
    """A drive's EDS (or DCF) as the dictionary of node ``node_id``; an EdsError names the file
    and lists every missing or mismatched object the link needs in ``mode`` (0x6060)."""
    try:
        od = canopen.import_od(str(path), node_id)
    except FileNotFoundError:
        raise EdsError(f"EDS {path}: no such file") from None
    except Exception as exc:  # configparser's and canopen's own errors: the file is not an EDS
        raise EdsError(f"EDS {path}: cannot be read as an EDS ({type(exc).__name__}: {exc})") from None
    found = problems(od, mode)
    if found:
        raise EdsError(
            f"EDS {path} (node {node_id}): the link cannot run on this drive's dictionary: "
            + "; ".join(found)
        )
    return od


def export(od: odict.ObjectDictionary, path: str | Path) -> None:
    """Write ``od`` as an EDS with the PDO COB-IDs relative to the node id (``$NODEID+...``)."""
    for (index, sub), base in RELATIVE_COB_IDS.items():
        var = _entry(od, index, sub)
        if var is not None:
            var.default_raw = f"$NODEID+0x{base:X}"  # type: ignore[attr-defined]  # read by export_od
    canopen.export_od(od, str(path), doc_type="eds")


def write_shipped(path: str | Path = SHIPPED) -> None:
    """Regenerate the shipped EDS from the dictionary in code (``hal.can.link.cia402_dictionary``)."""
    from hal.can.link import cia402_dictionary  # the link imports this module

    od = cia402_dictionary(1)
    od.node_id = None
    info = od.device_information
    info.vendor_name = "scara-vibration"
    info.product_name = "emulated CiA 402 CST/CSP servo drive (hal.can.emulator)"
    info.allowed_baudrates = set(EMULATED_BITRATES)
    info.nr_of_RXPDO = info.nr_of_TXPDO = 1
    export(od, path)

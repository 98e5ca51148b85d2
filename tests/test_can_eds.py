"""A real drive on a real bus: the shipped EDS, a drive's EDS checked on open, a cell's own
``canopen.Network``, and the bus options (bit rate, node ids, can.Bus arguments, python-can's
configuration) from the ``--backend`` spec and the CAN flags."""

from __future__ import annotations

import argparse
import socket
import uuid
from pathlib import Path

import can
import canopen
import pytest
from canopen import objectdictionary as odict

from controller.loop import Mode, Request, new_state
from hal.can import eds
from hal.can.emulator import CanDriveEmulator
from hal.can.link import CanLinkConfig, CanOpenLink, cia402_dictionary
from hal.emulated_drive import EmulatedDrive
from sim_backend.physics.plant import Plant
from sim_backend.physics.robots import get_robot
from tools.backends.can import can_spec_options, link_config, python_can_config, start_can_emulated
from tools.backends.registry import add_can_arguments, open_backend, with_can_flags
from tools.errors import UserError
from tools.runners.cycle import run_cycle
from tools.runners.standard import controller_config

ROBOT = get_robot("robot1")
CFG = controller_config(ROBOT, "original")
SLOW = {"rx_timeout_s": 0.25, "heartbeat_period_ms": 50, "heartbeat_timeout_ms": 500}  # a loaded CI


def _entries(od: odict.ObjectDictionary) -> dict[tuple[int, int], tuple]:
    out = {}
    for obj in od.values():
        members = [obj] if isinstance(obj, odict.ODVariable) else [obj[s] for s in obj.subindices]
        for v in members:
            out[(v.index, v.subindex)] = (v.name, v.data_type, v.access_type, bool(v.pdo_mappable), v.default)
    return out


@pytest.mark.parametrize("node_id", [1, 2, 5, 127])
def test_the_shipped_eds_is_the_dictionary_in_code(node_id):
    shipped = _entries(canopen.import_od(str(eds.SHIPPED), node_id))
    code = _entries(cia402_dictionary(node_id))
    assert shipped == code  # every object, type, access, mapping and default (COB-IDs per node)
    assert shipped[(0x1400, 1)][4] == 0x200 + node_id and shipped[(0x1800, 1)][4] == 0x180 + node_id


def test_write_shipped_regenerates_the_same_dictionary(tmp_path):
    out = tmp_path / "drive.eds"
    eds.write_shipped(out)
    assert _entries(canopen.import_od(str(out), 3)) == _entries(canopen.import_od(str(eds.SHIPPED), 3))
    assert "$NODEID+0x200" in out.read_text() and "BaudRate_1000=1" in out.read_text()


def test_the_dictionary_in_code_has_everything_the_link_needs():
    assert eds.problems(cia402_dictionary(1)) == []


def _without(od: odict.ObjectDictionary, n: eds.Needed) -> None:
    obj = od[n.index]
    if isinstance(obj, odict.ODVariable):
        del od.indices[n.index]
        del od.names[obj.name]
    else:
        del obj.subindices[n.sub]


@pytest.mark.parametrize("needed", eds.REQUIRED, ids=[f"{n.index:04X}.{n.sub}" for n in eds.REQUIRED])
def test_each_needed_object_missing_or_wrong_is_named(needed):
    where = f"0x{needed.index:04X}"
    od = canopen.import_od(str(eds.SHIPPED), 1)
    _without(od, needed)
    found = eds.problems(od)
    assert len(found) == 1 and found[0].startswith(where) and found[0].endswith("missing"), found

    od = canopen.import_od(str(eds.SHIPPED), 1)
    var = eds._entry(od, needed.index, needed.sub)
    var.data_type = odict.UNSIGNED8 if needed.data_type != odict.UNSIGNED8 else odict.UNSIGNED16
    found = eds.problems(od)
    assert len(found) == 1 and where in found[0] and "the link needs" in found[0], found

    od = canopen.import_od(str(eds.SHIPPED), 1)
    var = eds._entry(od, needed.index, needed.sub)
    var.access_type = "ro" if "w" in needed.access else "wo"
    found = eds.problems(od)
    verb = "writes" if "w" in needed.access else "reads"
    assert len(found) == 1 and where in found[0] and f"the link {verb} it" in found[0], found

    if needed.mapped:
        od = canopen.import_od(str(eds.SHIPPED), 1)
        eds._entry(od, needed.index, needed.sub).pdo_mappable = False
        found = eds.problems(od)
        assert len(found) == 1 and "not PDO-mappable" in found[0], found


def _edited_eds(tmp_path, drop: tuple[str, ...] = (), replace: tuple[tuple[str, str], ...] = ()) -> str:
    """The shipped EDS with whole sections dropped and lines replaced, as a real drive's would differ."""
    out, skip = [], False
    for line in eds.SHIPPED.read_text().splitlines():
        if line.startswith("["):
            skip = line.strip("[]") in drop
        if not skip:
            out.append(line)
    text = "\n".join(out) + "\n"
    for old, new in replace:
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / f"drive-{uuid.uuid4().hex[:6]}.eds"
    path.write_text(text)
    return str(path)


def test_load_checked_lists_everything_missing_in_one_message(tmp_path):
    path = _edited_eds(tmp_path, drop=("6071", "6076"))
    with pytest.raises(eds.EdsError) as exc:
        eds.load_checked(path, 1)
    msg = str(exc.value)
    assert "\n" not in msg and path in msg and "(node 1)" in msg
    assert "0x6071 Target torque: missing" in msg and "0x6076 Motor rated torque: missing" in msg


def test_load_checked_refuses_a_file_that_is_not_an_eds(tmp_path):
    with pytest.raises(eds.EdsError, match="no such file"):
        eds.load_checked(tmp_path / "none.eds", 1)
    bad = tmp_path / "bad.eds"
    bad.write_text("[1000]\nDataType=banana\n")
    with pytest.raises(eds.EdsError, match="cannot be read as an EDS"):
        eds.load_checked(bad, 1)


def test_config_takes_no_eds_one_or_one_per_node():
    base = {"channel": "x", "counts_per_rad": (1.0, 1.0)}
    for files in ((), ("a",), ("a", "b")):
        assert CanLinkConfig(**base, eds=files).eds == files
    with pytest.raises(ValueError, match="one per node"):
        CanLinkConfig(**base, eds=("a", "b", "c"))


def _enable_and_cycle(link, ticks: int = 30):
    state = new_state(CFG)
    run_cycle(link, state, 0, Request.ENABLE)
    for tick in range(1, ticks):
        run_cycle(link, state, tick)
    return state


def test_the_link_runs_on_the_shipped_eds_per_node():
    s = start_can_emulated(ROBOT, CFG, (0.0, 0.0), eds=(str(eds.SHIPPED), str(eds.SHIPPED)))
    try:
        assert all(ax.node.object_dictionary is not None for ax in s.link._axes)
        state = _enable_and_cycle(s.link)
        assert state.mode is Mode.IDLE and not state.latch.active, state.latch.first
    finally:
        s.close()


def test_an_eds_without_what_the_link_needs_is_refused_before_any_sdo(tmp_path):
    path = _edited_eds(
        tmp_path,
        replace=(
            (
                "[6040]\nParameterName=Controlword\nObjectType=0x7\nDataType=0x0006\nAccessType=rw",
                "[6040]\nParameterName=Controlword\nObjectType=0x7\nDataType=0x0006\nAccessType=ro",
            ),
        ),
    )
    with pytest.raises(eds.EdsError, match=r"0x6040 Controlword: access 'ro', the link writes it"):
        start_can_emulated(ROBOT, CFG, (0.0, 0.0), eds=(path,))


def _emulator(node_ids=(1, 2)) -> tuple[CanDriveEmulator, str]:
    channel = f"scara-{uuid.uuid4().hex[:10]}-eds"
    plant = Plant(ROBOT, dt=CFG.period_s, seed=0)
    return CanDriveEmulator(EmulatedDrive(plant), channel, node_ids=node_ids).start(), channel


def test_the_link_joins_a_cells_network_and_leaves_it_running():
    emu, channel = _emulator()
    net = canopen.Network()
    net.connect(interface="virtual", channel=channel)
    other = canopen.RemoteNode(9, cia402_dictionary(9))  # another node of the cell
    net.add_node(other)
    try:
        link = CanOpenLink(link_config(CFG, "unused", "unused", **SLOW), network=net)
        link.open()
        assert set(net) == {1, 2, 9}
        state = _enable_and_cycle(link)
        assert state.mode is Mode.IDLE and not state.latch.active, state.latch.first
        link.close()
        assert set(net) == {9} and net.bus is not None and link.network is None
        net.send_message(0x000, bytes([0x01, 0x00]))  # the cell's network still sends
    finally:
        net.disconnect()
        emu.stop()


def test_a_given_network_must_be_connected():
    link = CanOpenLink(link_config(CFG, "x", "virtual"), network=canopen.Network())
    with pytest.raises(RuntimeError, match="not connected"):
        link.open()


def test_the_bitrate_and_bus_arguments_reach_can_bus(monkeypatch):
    seen = {}
    real_bus = can.Bus

    def spy(*args, **kwargs):
        seen.update(kwargs)
        return real_bus(*args, **kwargs)

    monkeypatch.setattr(canopen.network.can, "Bus", spy)
    emu, channel = _emulator()
    try:
        link = CanOpenLink(
            link_config(CFG, channel, "virtual", bitrate=500_000, bus_kwargs={"rx_queue_size": 0}, **SLOW)
        )
        link.open()
        link.close()
    finally:
        emu.stop()
    assert seen["bitrate"] == 500_000 and seen["rx_queue_size"] == 0 and seen["channel"] == channel


def test_spec_options_node_ids_eds_and_bus_arguments():
    opts = can_spec_options(
        "s", "pcan", "bitrate=500000&node_ids=3,4&eds=a.eds,b.eds&bus.fd=true&bus.state=x"
    )
    assert opts == {
        "bitrate": 500_000,
        "node_ids": (3, 4),
        "eds": ("a.eds", "b.eds"),
        "bus_kwargs": {"fd": True, "state": "x"},
    }
    for bad, why in (
        ("node_ids=3", "two different node ids"),
        ("node_ids=3,3", "two different node ids"),
        ("node_ids=0,128", "two different node ids"),
        ("bitrate=1&bitrate=2", "given twice"),
        ("bus.fd=1&bus.fd=0", "given twice"),
        ("bus.bitrate=500000", "bitrate="),
        ("colour=red", "bad option"),
    ):
        with pytest.raises(UserError, match=why):
            can_spec_options("s", "pcan", bad)


def test_the_can_flags_fold_into_the_spec():
    parser = argparse.ArgumentParser()
    add_can_arguments(parser)
    args = parser.parse_args(
        ["-b", "250000", "--node-ids", "5,6", "--eds", "t.eds", "r.eds", "--bus-kwargs", '{"fd": false}']
    )
    spec = with_can_flags("can:can0@pcan?heartbeat_ms=50", args)
    assert spec == "can:can0@pcan?heartbeat_ms=50&bitrate=250000&node_ids=5,6&eds=t.eds,r.eds&bus.fd=false"
    assert can_spec_options(spec, "pcan", spec.partition("?")[2])["bus_kwargs"] == {"fd": False}
    assert with_can_flags("sim", parser.parse_args([])) == "sim"
    with pytest.raises(UserError, match="for a can: backend"):
        with_can_flags("modbus-tcp:127.0.0.1:502", parser.parse_args(["-b", "1000000"]))
    for bad in ("[1]", "{fd"):
        with pytest.raises(UserError, match="--bus-kwargs"):
            with_can_flags("can:can0", parser.parse_args(["--bus-kwargs", bad]))


def test_python_cans_configuration_fills_what_the_spec_leaves_out(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HOME", str(tmp_path))
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG", "CAN_CONFIG_CONTEXT"):
        monkeypatch.delenv(name, raising=False)
    assert python_can_config("can0", "") == ("can0", "socketcan", None)
    with pytest.raises(UserError, match="configure python-can"):
        python_can_config("", "")
    monkeypatch.setenv("CAN_INTERFACE", "pcan")
    monkeypatch.setenv("CAN_CHANNEL", "PCAN_USBBUS1")
    monkeypatch.setenv("CAN_BITRATE", "500000")
    assert python_can_config("", "") == ("PCAN_USBBUS1", "pcan", 500_000)
    assert python_can_config("can1", "socketcan") == ("can1", "socketcan", 500_000)


def test_a_can_backend_with_node_ids_and_eds_opens_through_the_registry():
    emu, channel = _emulator(node_ids=(3, 4))
    spec = f"can:{channel}@virtual?node_ids=3,4&eds={eds.SHIPPED}&heartbeat_ms=50&heartbeat_timeout_ms=500"
    try:
        session = open_backend(spec, ROBOT, CFG, (0.0, 0.0))
        try:
            assert [ax.node.id for ax in session.link._axes] == [3, 4]
            assert session.link.cfg.eds == (str(eds.SHIPPED),)
        finally:
            session.close()
    finally:
        emu.stop()


ARPHRD_CAN = 280  # /sys/class/net/*/type of a CAN interface (linux/if_arp.h)


def _vcan_up() -> str:
    """The name of a vcan interface that is up, or skip with the reason."""
    try:
        socket.socket(socket.PF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except (OSError, AttributeError) as exc:
        pytest.skip(f"the kernel has no SocketCAN here (socket(PF_CAN): {exc}); see docs/can.md")
    for dev in sorted(Path("/sys/class/net").iterdir()):
        kind = (dev / "type").read_text().strip() if (dev / "type").exists() else ""
        state = (dev / "flags").read_text().strip() if (dev / "flags").exists() else "0"
        if dev.name.startswith("vcan") and kind == str(ARPHRD_CAN) and int(state, 16) & 0x1:
            return dev.name
    pytest.skip(
        "no vcan interface is up (sudo modprobe vcan && sudo ip link add dev vcan0 type vcan && "
        "sudo ip link set up vcan0; docs/can.md)"
    )


def test_socketcan_on_a_vcan_interface():
    channel = _vcan_up()
    plant = Plant(ROBOT, dt=CFG.period_s, seed=0)
    emu = CanDriveEmulator(EmulatedDrive(plant), channel, interface="socketcan", node_ids=(11, 12)).start()
    try:
        link = CanOpenLink(link_config(CFG, channel, "socketcan", node_ids=(11, 12), **SLOW))
        link.open()
        try:
            state = _enable_and_cycle(link)
            assert state.mode is Mode.IDLE and not state.latch.active, state.latch.first
        finally:
            link.close()
    finally:
        emu.stop()

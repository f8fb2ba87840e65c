"""Frame logs: Tx/Rx direction as CANoe reads it, the DBC in MF4 logs, write errors raised."""

from __future__ import annotations

import can
import pytest

from hil.host.recording.frames import CONTRACT_DBC, FrameLog, check_frame_log_suffix
from hil.host.recording.hdf5 import RecorderError
from hil.link.contract import load_contract


def _frames() -> list[can.Message]:
    contract = load_contract()
    cmd = contract.command.sender_state()
    sent = [can.Message(arbitration_id=contract.command.frame_id, is_extended_id=False,
                        data=cmd.pack(k, 10.0, 5.0, 0.5), timestamp=1.0 + k * 1e-3, is_rx=False)
            for k in range(5)]
    received = [can.Message(arbitration_id=contract.feedback.frame_id, is_extended_id=False,
                            data=bytes(8), timestamp=1.0005 + k * 1e-3, is_rx=True)
                for k in range(4)]
    return sent + received


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".mf4"])
def test_direction_survives_read_back(tmp_path, suffix) -> None:
    path = tmp_path / f"frames{suffix}"
    log = FrameLog(path)
    for msg in _frames():
        log(msg)
    log.stop()
    with can.LogReader(str(path)) as reader:
        back = list(reader)
    assert len(back) == 9
    tx = {m.arbitration_id for m in back if not m.is_rx}
    rx = {m.arbitration_id for m in back if m.is_rx}
    contract = load_contract()
    assert tx == {contract.command.frame_id}
    assert rx == {contract.feedback.frame_id}


def test_mf4_log_decodes_with_the_project_dbc_through_asammdf(tmp_path) -> None:
    from asammdf import MDF

    path = tmp_path / "frames.mf4"
    log = FrameLog(path)
    for msg in _frames():
        log(msg)
    log.stop()
    with MDF(path) as mdf:
        decoded = mdf.extract_bus_logging({"CAN": [(str(CONTRACT_DBC), 0)]})
        names = {ch.name for group in decoded.groups for ch in group.channels}
        assert {"tau_en", "w_vd", "thr"} <= names
        tau = decoded.get("tau_en")
        assert len(tau.samples) == 5 and abs(float(tau.samples[0]) - 10.0) < 0.1


def test_dbc_names_its_bus(tmp_path) -> None:
    import cantools

    db = cantools.database.load_file(str(CONTRACT_DBC), strict=True)
    assert db.dbc.attributes["BusType"].value == "CAN"
    assert db.dbc.attributes["DBName"].value == "motorcycle"


def test_write_error_is_kept_and_raised(tmp_path, monkeypatch) -> None:
    log = FrameLog(tmp_path / "frames.blf")

    def full(msg):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(log._writer, "on_message_received", full)
    with pytest.raises(RecorderError, match="No space left"):
        log(_frames()[0])
    with pytest.raises(RecorderError):  # every later frame too
        log(_frames()[1])
    assert isinstance(log.error, OSError)
    monkeypatch.undo()
    with pytest.raises(RecorderError):
        log.stop()


def test_suffixes() -> None:
    assert check_frame_log_suffix("x.mf4") == ""
    assert ".mf4" in check_frame_log_suffix("x.txt")

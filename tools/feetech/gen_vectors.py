#!/usr/bin/env python3
"""Record byte-exact Feetech STS3215 ("protocol 0") parity vectors from the
official Python SDK (PyPI package `feetech-servo-sdk`, module `scservo_sdk`).

The SDK is driven through a pseudo-terminal: `os.openpty()` gives a
master/slave pair, the slave is put in raw mode and handed to the SDK as its
serial port, and this script plays the bus on the master side. Every byte the
SDK writes is read back from the master and recorded. Status replies are
constructed here (per the protocol, with our own checksum) and queued on the
master *before* the SDK call, so the SDK finds them in its input buffer; the
value the SDK decodes from them is recorded alongside. No threads, no clocks in
the output: the script is deterministic and its output is stable byte for byte.

Setup (throwaway venv, nothing installed system-wide):

    python3 -m venv /tmp/feetech-venv
    /tmp/feetech-venv/bin/pip install feetech-servo-sdk==1.0.0
    /tmp/feetech-venv/bin/python tools/feetech/gen_vectors.py > tools/feetech/vectors.json

(`--check FILE` instead compares the freshly generated vectors with FILE and
exits non-zero on any difference.)

The Rust test in `ace-backends/src/so101/protocol.rs` reads vectors.json and
asserts that the Rust encoder/parser agrees with every vector.
"""

import json
import os
import select
import sys
import tty

try:
    import scservo_sdk as sdk
except ImportError:  # pragma: no cover - documented setup above
    sys.exit("scservo_sdk not importable: see the venv setup in this file's header")

# Control-table addresses used below (STS3215, see control_table.rs).
ADDR_MODEL_NUMBER = 3
ADDR_HOMING_OFFSET = 31
ADDR_TORQUE_ENABLE = 40
ADDR_GOAL_POSITION = 42
ADDR_GOAL_VELOCITY = 46
ADDR_PRESENT_POSITION = 56
ADDR_PRESENT_VELOCITY = 58

RESULT_NAMES = {
    sdk.COMM_SUCCESS: "COMM_SUCCESS",
    sdk.COMM_PORT_BUSY: "COMM_PORT_BUSY",
    sdk.COMM_TX_FAIL: "COMM_TX_FAIL",
    sdk.COMM_RX_FAIL: "COMM_RX_FAIL",
    sdk.COMM_TX_ERROR: "COMM_TX_ERROR",
    sdk.COMM_RX_WAITING: "COMM_RX_WAITING",
    sdk.COMM_RX_TIMEOUT: "COMM_RX_TIMEOUT",
    sdk.COMM_RX_CORRUPT: "COMM_RX_CORRUPT",
    sdk.COMM_NOT_AVAILABLE: "COMM_NOT_AVAILABLE",
}


def hexs(data):
    return bytes(data).hex()


def status_packet(servo_id, error, params):
    """Build a status packet FF FF ID LEN ERR P.. CHK independently of the SDK."""
    body = [servo_id, len(params) + 2, error] + list(params)
    return bytes([0xFF, 0xFF] + body + [(~sum(body)) & 0xFF])


class PtyBus:
    """The bus side of a pseudo-terminal whose slave end the SDK opens."""

    def __init__(self):
        self.master, self.slave = os.openpty()
        # Raw mode on the slave; keep the slave fd open for the whole run so the
        # SDK closing/reopening its port never hangs up the master.
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)

    def queue_reply(self, data):
        os.write(self.master, bytes(data))

    def drain_tx(self):
        """Everything the SDK has written so far."""
        out = b""
        while True:
            ready, _, _ = select.select([self.master], [], [], 0.05)
            if not ready:
                return out
            out += os.read(self.master, 4096)

    def close(self):
        os.close(self.master)
        os.close(self.slave)


def main():
    bus = PtyBus()
    port = sdk.PortHandler(bus.path)
    if not port.openPort():
        sys.exit("openPort failed on " + bus.path)
    ph = sdk.PacketHandler(0)  # protocol 0 = STS/SMS series, little-endian
    vectors = []

    def instr(name, description, tx, **fields):
        vectors.append(dict(name=name, kind="instruction", description=description,
                            bytes_hex=hexs(tx), **fields))

    def status(name, description, rx, **fields):
        vectors.append(dict(name=name, kind="status", description=description,
                            bytes_hex=hexs(rx), **fields))

    # --- PING id 1 (the SDK's ping() also READs Model_Number afterwards) -----
    ping_reply = status_packet(1, 0, [])
    model_reply = status_packet(1, 0, [0x09, 0x03])  # 777 = sts3215, LE
    bus.queue_reply(ping_reply + model_reply)
    model, result, err = ph.ping(port, 1)
    tx = bus.drain_tx()
    ping_tx, model_tx = tx[:6], tx[6:]
    assert len(model_tx) == 8, tx.hex()
    instr("ping_id1", "PacketHandler.ping(port, 1): the PING packet",
          ping_tx, instruction="PING", id=1, params_hex="")
    instr("ping_id1_model_number_read",
          "PacketHandler.ping(port, 1): the READ of Model_Number (addr 3, 2 bytes) it sends after the PING reply",
          model_tx, instruction="READ", id=1, address=ADDR_MODEL_NUMBER, length=2)
    status("status_ping_id1", "empty status reply to PING id 1; fed to the SDK",
           ping_reply, id=1, error=0, params_hex="", sdk_result=RESULT_NAMES[result])
    status("status_model_number_id1",
           "reply to the Model_Number READ: 777 little-endian; SDK ping() returned the model number",
           model_reply, id=1, error=0, params_hex="0903", sdk_value=model,
           sdk_result=RESULT_NAMES[result], sdk_error=err)

    # --- READ Present_Position (2 bytes) of id 1, answered with 2048 ---------
    reply = status_packet(1, 0, [0x00, 0x08])
    bus.queue_reply(reply)
    value, result, err = ph.read2ByteTxRx(port, 1, ADDR_PRESENT_POSITION)
    instr("read_present_position_id1", "read2ByteTxRx(port, 1, 56)", bus.drain_tx(),
          instruction="READ", id=1, address=ADDR_PRESENT_POSITION, length=2)
    status("status_present_position_id1_2048", "reply to that READ; the SDK decoded the word",
           reply, id=1, error=0, params_hex="0008", sdk_value=value,
           sdk_result=RESULT_NAMES[result], sdk_error=err)

    # --- Same READ, reply preceded by line garbage (parser must resync) -------
    reply = status_packet(1, 0, [0xFF, 0x0F])  # 4095
    garbage = bytes([0x00, 0x13, 0xFF, 0x7E])
    bus.queue_reply(garbage + reply)
    value, result, err = ph.read2ByteTxRx(port, 1, ADDR_PRESENT_POSITION)
    bus.drain_tx()
    status("status_present_position_after_garbage",
           "4 garbage bytes then a valid reply (4095); the SDK skips to the FF FF header",
           garbage + reply, id=1, error=0, params_hex="ff0f", skipped=len(garbage),
           sdk_value=value, sdk_result=RESULT_NAMES[result], sdk_error=err)

    # --- Reply with error flags set (overheat 0x04 | overload 0x20) ------------
    reply = status_packet(1, 0x24, [0x10, 0x02])
    bus.queue_reply(reply)
    value, result, err = ph.read2ByteTxRx(port, 1, ADDR_PRESENT_POSITION)
    bus.drain_tx()
    status("status_error_overheat_overload",
           "reply with ERR = 0x24 (overheat | overload); the SDK still returns the data and the error byte",
           reply, id=1, error=0x24, params_hex="1002", sdk_value=value,
           sdk_result=RESULT_NAMES[result], sdk_error=err,
           sdk_error_text=ph.getRxPacketError(err))

    # --- Reply with a wrong checksum -----------------------------------------
    good = status_packet(1, 0, [0x00, 0x08])
    bad = good[:-1] + bytes([good[-1] ^ 0x5A])
    bus.queue_reply(bad)
    value, result, err = ph.read2ByteTxRx(port, 1, ADDR_PRESENT_POSITION)
    bus.drain_tx()
    status("status_bad_checksum", "a reply whose checksum byte is wrong; the SDK rejects it",
           bad, id=1, expected_checksum=good[-1], found_checksum=bad[-1],
           sdk_result=RESULT_NAMES[result])

    # --- READ Present_Velocity answered with a negative value (bit 15) -------
    reply = status_packet(2, 0, [0x64, 0x80])  # sign-magnitude -100
    bus.queue_reply(reply)
    raw, result, err = ph.read2ByteTxRx(port, 2, ADDR_PRESENT_VELOCITY)
    instr("read_present_velocity_id2", "read2ByteTxRx(port, 2, 58)", bus.drain_tx(),
          instruction="READ", id=2, address=ADDR_PRESENT_VELOCITY, length=2)
    status("status_present_velocity_negative",
           "Present_Velocity 0x8064; SCS_TOHOST(raw, 15) gives -100",
           reply, id=2, error=0, params_hex="6480", sdk_value=raw,
           sdk_signed=sdk.SCS_TOHOST(raw, 15), sign_bit=15, sdk_result=RESULT_NAMES[result])

    # --- WRITE Goal_Position 2048 to id 3 (acked) ----------------------------
    ack = status_packet(3, 0, [])
    bus.queue_reply(ack)
    result, err = ph.write2ByteTxRx(port, 3, ADDR_GOAL_POSITION, 2048)
    instr("write_goal_position_id3_2048", "write2ByteTxRx(port, 3, 42, 2048)", bus.drain_tx(),
          instruction="WRITE", id=3, address=ADDR_GOAL_POSITION, register="Goal_Position",
          value=2048, data_hex="0008", sdk_result=RESULT_NAMES[result])
    status("status_write_ack_id3", "empty ack for the WRITE to id 3", ack, id=3, error=0,
           params_hex="")

    # --- WRITE Torque_Enable 0 to broadcast (no reply expected) --------------
    result, err = ph.write1ByteTxRx(port, sdk.BROADCAST_ID, ADDR_TORQUE_ENABLE, 0)
    instr("write_torque_enable_broadcast_0", "write1ByteTxRx(port, 0xFE, 40, 0); broadcast, no reply",
          bus.drain_tx(), instruction="WRITE", id=0xFE, address=ADDR_TORQUE_ENABLE,
          register="Torque_Enable", value=0, data_hex="00", sdk_result=RESULT_NAMES[result])

    # --- WRITE Goal_Velocity -100 (sign bit 15) to id 2 -----------------------
    raw = sdk.SCS_TOSCS(-100, 15)
    bus.queue_reply(status_packet(2, 0, []))
    result, err = ph.write2ByteTxRx(port, 2, ADDR_GOAL_VELOCITY, raw)
    instr("write_goal_velocity_id2_minus100", "write2ByteTxRx(port, 2, 46, SCS_TOSCS(-100, 15))",
          bus.drain_tx(), instruction="WRITE", id=2, address=ADDR_GOAL_VELOCITY,
          register="Goal_Velocity", value=-100, raw=raw, data_hex="6480")

    # --- WRITE Homing_Offset -500 (sign bit 11) to id 4 -----------------------
    raw = sdk.SCS_TOSCS(-500, 11)
    bus.queue_reply(status_packet(4, 0, []))
    result, err = ph.write2ByteTxRx(port, 4, ADDR_HOMING_OFFSET, raw)
    instr("write_homing_offset_id4_minus500", "write2ByteTxRx(port, 4, 31, SCS_TOSCS(-500, 11))",
          bus.drain_tx(), instruction="WRITE", id=4, address=ADDR_HOMING_OFFSET,
          register="Homing_Offset", value=-500, raw=raw, data_hex="f409")

    # --- REG_WRITE + ACTION ----------------------------------------------------
    bus.queue_reply(status_packet(5, 0, []))
    ph.regWriteTxRx(port, 5, ADDR_GOAL_POSITION, 2, [0xE8, 0x03])
    instr("reg_write_goal_position_id5_1000", "regWriteTxRx(port, 5, 42, 2, [0xE8, 0x03])",
          bus.drain_tx(), instruction="REG_WRITE", id=5, address=ADDR_GOAL_POSITION,
          register="Goal_Position", value=1000, data_hex="e803")
    ph.action(port, sdk.BROADCAST_ID)
    instr("action_broadcast", "action(port, 0xFE)", bus.drain_tx(), instruction="ACTION",
          id=0xFE, params_hex="")

    # --- SYNC_WRITE Goal_Position to ids 1..6 ----------------------------------
    goals = {1: 1100, 2: 1200, 3: 1300, 4: 1400, 5: 1500, 6: 1600}
    gsw = sdk.GroupSyncWrite(port, ph, ADDR_GOAL_POSITION, 2)
    for sid, goal in goals.items():
        assert gsw.addParam(sid, [sdk.SCS_LOBYTE(goal), sdk.SCS_HIBYTE(goal)])
    result = gsw.txPacket()
    instr("sync_write_goal_position_ids1to6", "GroupSyncWrite(port, ph, 42, 2) ids 1..6, goals 1100..1600",
          bus.drain_tx(), instruction="SYNC_WRITE", id=0xFE, address=ADDR_GOAL_POSITION,
          length=2, register="Goal_Position",
          entries=[dict(id=sid, value=goal) for sid, goal in goals.items()],
          sdk_result=RESULT_NAMES[result])

    # --- SYNC_WRITE Torque_Enable 1 to ids 1..6 (1-byte entries) ---------------
    gsw = sdk.GroupSyncWrite(port, ph, ADDR_TORQUE_ENABLE, 1)
    for sid in range(1, 7):
        assert gsw.addParam(sid, [1])
    gsw.txPacket()
    instr("sync_write_torque_enable_ids1to6", "GroupSyncWrite(port, ph, 40, 1) ids 1..6, value 1",
          bus.drain_tx(), instruction="SYNC_WRITE", id=0xFE, address=ADDR_TORQUE_ENABLE,
          length=1, register="Torque_Enable",
          entries=[dict(id=sid, value=1) for sid in range(1, 7)])

    # --- SYNC_READ Present_Position for ids 1..6 -------------------------------
    present = {1: 2047, 2: 1024, 3: 3000, 4: 0, 5: 4095, 6: 512}
    replies = b"".join(status_packet(sid, 0, [pos & 0xFF, pos >> 8]) for sid, pos in present.items())
    bus.queue_reply(replies)
    gsr = sdk.GroupSyncRead(port, ph, ADDR_PRESENT_POSITION, 2)
    for sid in present:
        assert gsr.addParam(sid)
    result = gsr.txRxPacket()
    decoded = [dict(id=sid, value=gsr.getData(sid, ADDR_PRESENT_POSITION, 2)) for sid in present]
    instr("sync_read_present_position_ids1to6", "GroupSyncRead(port, ph, 56, 2) ids 1..6",
          bus.drain_tx(), instruction="SYNC_READ", id=0xFE, address=ADDR_PRESENT_POSITION,
          length=2, ids=list(present))
    status("status_sync_read_replies_ids1to6",
           "the six concatenated READ-style replies to that SYNC_READ, in request order; values as the SDK decoded them",
           replies, address=ADDR_PRESENT_POSITION, length=2, replies=decoded,
           sdk_result=RESULT_NAMES[result])

    port.closePort()
    bus.close()
    return vectors


if __name__ == "__main__":
    out = json.dumps(main(), indent=1) + "\n"
    if len(sys.argv) == 3 and sys.argv[1] == "--check":
        with open(sys.argv[2]) as f:
            if f.read() != out:
                sys.exit(sys.argv[2] + " differs from freshly generated vectors")
        print("vectors match " + sys.argv[2])
    else:
        sys.stdout.write(out)

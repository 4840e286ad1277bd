"""scservo_sdk side of the so101 bus bench: per cycle, one GroupSyncRead of Present_Position
(6 servos) and one GroupSyncWrite of Goal_Position (6 servos), timed with perf_counter.

Usage: python bench_scservo.py PORT CYCLES  -> prints one JSON list of cycle times in ms.
Run by `so101_bench.rs`; needs a venv with `feetech-servo-sdk==1.0.0`.
"""

import json
import sys
import time

import scservo_sdk as sdk

port_name, cycles = sys.argv[1], int(sys.argv[2])
ids = [1, 2, 3, 4, 5, 6]
port = sdk.PortHandler(port_name)
assert port.openPort(), "openPort failed"
assert port.setBaudRate(1_000_000), "setBaudRate failed"
ph = sdk.PacketHandler(0)
reader = sdk.GroupSyncRead(port, ph, 56, 2)
for i in ids:
    reader.addParam(i)
writer = sdk.GroupSyncWrite(port, ph, 42, 2)
times = []
failures = 0
for _ in range(cycles):
    t = time.perf_counter()
    if reader.txRxPacket() != sdk.COMM_SUCCESS:
        failures += 1
        continue
    writer.clearParam()
    for i in ids:
        p = reader.getData(i, 56, 2)
        writer.addParam(i, [sdk.SCS_LOBYTE(p), sdk.SCS_HIBYTE(p)])
    writer.txPacket()
    times.append((time.perf_counter() - t) * 1e3)
port.closePort()
print(json.dumps({"times_ms": times, "failures": failures}))

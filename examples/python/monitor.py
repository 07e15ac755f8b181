"""Print a running group's tracking error live: a monitor beside the loop, not in it.

    python3 examples/python/monitor.py GROUP [SECONDS]

Subscribes to the group's sensor samples (iceoryx2's Python package; see pi_controller.py
for the set-up) and prints, every 0.5 s, the RMS and max of y − ym over that window.
"""

import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import iceoryx2 as iox2  # noqa: E402

import hysteron_samples as hs  # noqa: E402


def main():
    if len(sys.argv) < 2:
        sys.exit("usage: monitor.py GROUP [SECONDS]  (GROUP as `hysteron status` lists it)")
    group = sys.argv[1]
    seconds = float(sys.argv[2]) if len(sys.argv) > 2 else float("inf")
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    node = iox2.NodeBuilder.new().config(hs.ipc_config(iox2)).create(iox2.ServiceType.Ipc)
    name = iox2.ServiceName.new(hs.service_name(group, hs.SensorSample.SERVICE))
    try:
        sensor = node.service_builder(name).publish_subscribe(hs.SensorSample).open()
    except Exception as e:  # noqa: BLE001 - iceoryx2 raises its own error types
        sys.exit(f"monitor: group {group!r} is not running ({e}); see `hysteron status`")
    sub = sensor.subscriber_builder().create()
    start = window_start = time.monotonic()
    sq, worst, n, last_seq = 0.0, 0.0, 0, None
    while time.monotonic() - start < seconds:
        s = sub.receive()
        if s is None:
            time.sleep(0.001)
        else:
            p = s.payload().contents
            if p.flags & hs.SensorFlags.LAST:
                break
            e = p.y - p.ym
            if math.isfinite(e):
                sq += e * e
                worst = max(worst, abs(e))
                n += 1
            last_seq = p.seq
        now = time.monotonic()
        if now - window_start >= 0.5 and n:
            print(f"seq {last_seq:>8}  y - ym: rms {math.sqrt(sq / n):.3e}  max {worst:.3e}  ({n} samples)", flush=True)
            sq, worst, n, window_start = 0.0, 0.0, 0, now


if __name__ == "__main__":
    main()

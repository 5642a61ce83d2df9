"""What a soak checks (pass/fail, :data:`CHECKS`) and what it reports against the floors (:data:`TARGETS`),
as data: read by :mod:`deploy.soak.analysis`, printed by ``remanip soak``."""

from __future__ import annotations

from common.topics import TABLE, TELEMETRY, subscriptions
from deploy.report.progress import RULE as PROGRESS_RULE

LOSS_MAX = 1e-3  #: [-] a check: messages missed by a receiver / messages sent, per topic and receiver
RSS_GROWTH_MAX_MB = 20.0  #: [MB] a check: RSS at the end minus RSS at the end of warm-up, per process
HEALTH_GAP_MAX_S = 3.0  #: [s] a check: the last health of every node is at most this old at the end
CHECKS = {"processes": "every process alive to the end, exit status 0, none restarted or killed",
          "health": f"health from every node, the last at most {HEALTH_GAP_MAX_S:g} s before the end",
          "statistics": "lateness and execution statistics for every task, a loop-latency histogram",
          "loss": f"per topic and receiver: missed / sent <= {LOSS_MAX:g}, and accepted at >= 80 % of the rate sent",
          "rss": f"per process: RSS growth after warm-up <= {RSS_GROWTH_MAX_MB:g} MB",
          "progress": PROGRESS_RULE,
          "excursion": "every minute: the largest distance of the true gripper from its reference within the steady "
                       "error (the window's median) + the base's travel while the arm holds + braking, its z part "
                       "within the steady z error + 0.02 m (deploy/report/excursion.py)"}
TARGETS = {"lateness": "each 1 kHz task: lateness p99 <= 1.5 x the bare loop's p99",
           "loop_latency": "arm-plant loop latency p50 <= 1.5 x the ping-pong round trip p50",
           "cpu": "plant + arm + base (+ telemetry): mean CPU < 1 core in total",
           "real_time": "plant time / wall time >= 0.99 over the window"}
#: which control nodes receive each topic (common.topics); the telemetry bridge, when recording, is checked apart
RECEIVERS = {t.key: t.receivers for t in TABLE}
#: what the telemetry bridge receives (deploy/telemetry/bridge.py), when the soak records
TELEMETRY_RECEIVES = subscriptions(TELEMETRY)

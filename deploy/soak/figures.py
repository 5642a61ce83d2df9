"""The soak's headline figures under stable keys (``report["figures"]`` of ``remanip soak --json``), and the
performance targets on them (docs/performance.md, "The soak's figures").

Every key is flat, in SI units (seconds, cores) or a plain ratio, and None when the run did not measure it
(no floors, no such task). Tools comparing soaks read these keys, not the nested task rows, which may grow.
"""

from __future__ import annotations

from common.topics import NODES

#: key -> what it is; the order is the order of the JSON map and of docs/performance.md
FIGURES = {
    "plant_step_exec_p50_s": "[s] plant/step execution time, median of the window",
    "arm_answer_exec_p50_s": "[s] arm/pid execution time (the answer to a joint state), median",
    "plant_step_late_p99_s": "[s] plant/step lateness p99",
    "plant_step_overrun_ratio": "[-] plant/step overruns / ticks in the window",
    "plant_step_late_p99_over_floor": "[-] plant/step lateness p99 / the bare loop's p99 (catch-up view)",
    "loop_latency_p50_s": "[s] arm-plant loop latency, median (measured in the plant)",
    "pingpong_p50_s": "[s] the bare zenoh ping-pong round trip, median (the floor of the loop latency)",
    "loop_latency_over_pingpong": "[-] loop latency p50 / ping-pong p50",
    "cpu_system_cores": "[cores] mean CPU of plant + arm + base over the window",
    "cpu_plant_cores": "[cores] mean CPU of the plant",
    "cpu_arm_cores": "[cores] mean CPU of the arm",
    "cpu_base_cores": "[cores] mean CPU of the base",
    "real_time_ratio": "[-] plant time / wall time over the window",
}
SYSTEM = NODES  #: the processes of the system's CPU figure (not the soak, not telemetry)

#: the performance targets: key -> (figure, limit, scale to the printed unit, rule)
TARGETS_15 = {
    "exec:plant/step": ("plant_step_exec_p50_s", 40.0, 1e6, "plant step exec p50 <= 40 us"),
    "exec:arm/pid": ("arm_answer_exec_p50_s", 30.0, 1e6, "arm answer exec p50 <= 30 us"),
    "late_p99:plant/step": ("plant_step_late_p99_s", 100.0, 1e6, "plant step lateness p99 <= 100 us"),
    "overruns:plant/step": ("plant_step_overrun_ratio", 0.01, 100.0, "plant step overruns <= 0.01 % of ticks"),
    "loop_latency_1.2": ("loop_latency_over_pingpong", 1.2, 1.0, "loop latency p50 <= 1.2 x the ping-pong p50"),
    "cpu_system": ("cpu_system_cores", 0.35, 1.0, "plant + arm + base <= 0.35 core"),
}


def _ratio(a: float | None, b: float | None) -> float | None:
    return a / b if a is not None and b else None


def figures(tasks: dict, procs: dict, floors: dict, real_time: float | None) -> dict:
    """The FIGURES of one soak from its task rows, process rows and merged floors (deploy.soak.analysis)."""
    step, pid = tasks.get("plant/step", {}), tasks.get("arm/pid", {})
    ll = tasks.get("plant/loop_latency", {})
    pp, loop = floors.get("pingpong") or {}, floors.get("loop_catch_up") or {}

    def cores(n: str) -> float | None:
        m = procs.get(n, {}).get("cpu_mean")
        return m / 100.0 if m is not None else None

    per = {n: cores(n) for n in SYSTEM}
    out = {
        "plant_step_exec_p50_s": step.get("exec_p50"),
        "arm_answer_exec_p50_s": pid.get("exec_p50"),
        "plant_step_late_p99_s": step.get("late_p99"),
        "plant_step_overrun_ratio": step.get("overrun_ratio"),
        "plant_step_late_p99_over_floor": _ratio(step.get("late_p99"), loop.get("p99")),
        "loop_latency_p50_s": ll.get("p50") if ll.get("n") else None,
        "pingpong_p50_s": pp.get("p50"),
        "loop_latency_over_pingpong": _ratio(ll.get("p50") if ll.get("n") else None, pp.get("p50")),
        "cpu_system_cores": sum(per.values()) if all(v is not None for v in per.values()) else None,
        "cpu_plant_cores": per["plant"], "cpu_arm_cores": per["arm"], "cpu_base_cores": per["base"],
        "real_time_ratio": real_time,
    }
    assert list(out) == list(FIGURES)  # one list of keys: this map and the documented one agree
    return out

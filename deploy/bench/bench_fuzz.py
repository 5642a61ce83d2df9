"""Fuzz every decoder at volume: ``python -m deploy.bench.bench_fuzz [--inputs N] [--seed S] [--atheris RUNS]``.

Runs the generators of :mod:`deploy.bench.fuzz_inputs` (the ones ``tests/common/test_fuzz.py`` runs a
few thousand times) over every message type, ``--inputs`` in total (default 120 000), and prints per
type: inputs, decode throughput [inputs/s] (decode only, generation excluded), accepted inputs and the
count of each MessageError reason; then per generator the same counts. Any exception other than
MessageError, or a verdict against the generator's expectation (a valid message refused, a broken one
accepted, an accepted message that does not round-trip), is a failure: the first few are printed and
the exit status is 1.

With ``--atheris RUNS`` (default 100 000; 0 skips) it then runs a coverage-guided libFuzzer campaign
with atheris (``pip install atheris``; not a dependency of remanip) in a child process, seeded with a
valid encoding of every type: the first byte of an input picks the type, the rest is the payload.
Skipped, with a message, when atheris is not installed. Figures, never assertions.
"""

from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import tempfile
import time
import traceback
from collections import Counter

from common.errors import MessageError
from common.messages import decode, encode
from deploy.bench.fuzz_inputs import GENERATORS, TYPES, check, valid_message

REASONS = ("format", "size", "version", "field", "type", "length", "nonfinite")


def run(n_inputs: int, seed: int) -> tuple[dict[str, Counter], dict[str, Counter], list[str]]:
    """Decode ``n_inputs`` generated inputs; returns counts per type, per generator, and failures."""
    rng = random.Random(seed)
    per_type: dict[str, Counter] = {c.__name__: Counter() for c in TYPES}
    per_gen: dict[str, Counter] = {g: Counter() for g in GENERATORS}
    failures: list[str] = []
    n_cell = max(1, n_inputs // (len(TYPES) * len(GENERATORS)))
    for cls in TYPES:
        tc = per_type[cls.__name__]
        for name, gen in GENERATORS.items():
            t0 = time.perf_counter()
            batch = [gen(rng, cls) for _ in range(n_cell)]
            t1 = time.perf_counter()
            for data, _ in batch:  # timed: the decoder alone
                try:
                    decode(cls, data)
                except Exception:  # noqa: BLE001 - MessageError, or a failure the oracle reports below
                    pass
            t2 = time.perf_counter()
            tc["inputs"] += n_cell
            tc["bytes"] += sum(len(d) for d, _ in batch)
            tc["t_gen"] += t1 - t0
            tc["t_decode"] += t2 - t1
            for data, expect in batch:
                try:
                    verdict = check(cls, data, expect)
                except Exception as e:  # noqa: BLE001 - a failure is what we are looking for
                    verdict = "FAIL"
                    if len(failures) < 5:
                        failures.append(f"{cls.__name__}/{name}: {type(e).__name__}: {str(e)[:300]}\n"
                                        f"  input {data[:80].hex()}...\n{traceback.format_exc(limit=3)}")
                tc[verdict] += 1
                per_gen[name][verdict] += 1
    return per_type, per_gen, failures


def _row(name: str, c: Counter, rate: str) -> str:
    return f"{name:<12}{c['inputs'] or sum(c[k] for k in ('ok', 'FAIL', *REASONS)):>8}{rate:>11}{c['ok']:>7}" + \
        "".join(f"{c[r]:>10}" for r in REASONS) + f"{c['FAIL']:>6}"


def report(per_type: dict[str, Counter], per_gen: dict[str, Counter]) -> None:
    head = f"{'':<12}{'inputs':>8}{'decode/s':>11}{'ok':>7}" + "".join(f"{r:>10}" for r in REASONS) + f"{'FAIL':>6}"
    print(head)
    total: Counter = Counter()
    for name, c in per_type.items():
        total.update(c)
        print(_row(name, c, f"{c['inputs'] / c['t_decode']:,.0f}"))
    print(_row("all", total, f"{total['inputs'] / total['t_decode']:,.0f}"))
    print(f"\n{total['bytes'] / total['inputs']:.0f} bytes per input on average; generating took "
          f"{total['t_gen']:.1f} s, decoding {total['t_decode']:.2f} s\n")
    print(f"{'generator':<12}" + head[12:])
    for name, c in per_gen.items():
        print(_row(name, c, ""))


# ---------------------------------------------------------------- atheris (coverage-guided, optional)

def _atheris_child(runs: int, corpus: str) -> None:
    import atheris  # noqa: PLC0415 - optional tool, child process only

    import common.messages as messages

    for f in vars(messages).values():  # coverage feedback from the decoder's own code only (fast start-up)
        if callable(f) and getattr(f, "__module__", "") == messages.__name__ and hasattr(f, "__code__"):
            atheris.instrument_func(f)
    reasons: Counter = Counter()

    def one_input(data: bytes) -> None:
        try:
            messages.decode(TYPES[data[0] % len(TYPES)] if data else TYPES[0], data[1:])
            reasons["ok"] += 1
        except MessageError as e:
            reasons[e.reason] += 1
        n = sum(reasons.values())
        if n % 10_000 == 0 or n >= runs:
            print("atheris verdicts after", n, "inputs:", dict(reasons.most_common()), flush=True)

    atheris.Setup([sys.argv[0], f"-runs={runs}", "-max_len=8192", f"-artifact_prefix={corpus}/",
                   "-print_final_stats=1", corpus], one_input)
    atheris.Fuzz()


def run_atheris(runs: int, seed: int) -> int:
    """Run the atheris campaign in a child process; returns its exit status (0 when skipped)."""
    try:
        import atheris  # noqa: F401, PLC0415
    except ImportError:
        print("atheris: skipped (not installed; `.venv/bin/pip install atheris` to run it)")
        return 0
    with tempfile.TemporaryDirectory(prefix="remanip-atheris-") as corpus:
        rng = random.Random(seed)
        for i, cls in enumerate(TYPES):
            with open(os.path.join(corpus, f"seed_{cls.__name__}"), "wb") as f:
                f.write(bytes([i]) + encode(valid_message(rng, cls)))
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "deploy.bench.bench_fuzz", "--atheris-child", str(runs),
                               "--corpus", corpus], capture_output=True, text=True)
        dt = time.perf_counter() - t0
        lines = (proc.stdout + proc.stderr).splitlines()
        verdicts = [ln for ln in lines if ln.startswith("atheris verdicts")][-1:]
        keep = verdicts + [ln for ln in lines if ln.startswith(("stat::", "Done", "==", "INFO: Seed"))]
        print(f"atheris: {runs} runs in {dt:.1f} s ({runs / dt:,.0f} inputs/s incl. start-up), exit {proc.returncode}")
        print("\n".join(keep if proc.returncode == 0 else lines[-40:]))
        return proc.returncode


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--inputs", type=int, default=120_000, help="generated inputs in total (default 120000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--atheris", type=int, default=100_000, metavar="RUNS", help="atheris runs (0: skip)")
    ap.add_argument("--atheris-child", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--corpus", default="", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.atheris_child:
        _atheris_child(a.atheris_child, a.corpus)
        return 0
    t0 = time.perf_counter()
    per_type, per_gen, failures = run(a.inputs, a.seed)
    print(f"generated fuzz, seed {a.seed}, {time.perf_counter() - t0:.1f} s wall\n")
    report(per_type, per_gen)
    for f in failures:
        print("\nFAILURE", f)
    status = 1 if failures else 0
    if a.atheris:
        print()
        status |= 1 if run_atheris(a.atheris, a.seed) else 0
    return status


if __name__ == "__main__":
    sys.exit(main())

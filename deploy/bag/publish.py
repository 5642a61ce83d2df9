"""A bus recording played back onto a live Zenoh bus (``remanip replay DIR --publish``).

The player takes the places of the plant, arm and base in the loopback mesh (it listens on ``port .. port + 2``;
:mod:`common.zenoh_config`), declares their liveliness tokens, and puts every recorded message's wire bytes on its
key at the recorded pace (absolute deadlines from the first message's receive time, divided by ``rate``), so that
``remanip topic``, ``top``, ``telemetry`` and the viewer join it as they join a run: by ``--port``, or by the run
file. It refuses to play onto a live run of the same robot
(a recorded plant's joint states would reach a real arm). The end of the recording or Ctrl-C stops it: the
session closes, the run file goes.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable

from common.clock import WallClock
from common.errors import BusError
from common.zenoh_config import tcp
from deploy.bag.read import Bag, BagError

PLACES = ("plant", "arm", "base")  #: the mesh places the player takes (telemetry stays free for the bridge)


def play(bag: Bag, rate: float = 1.0, port: int = 7447, robot: str = "xr4000",
         echo: Callable[[str], None] = print, stop: threading.Event | None = None, lead_s: float = 0.5,
         on_open: Callable[[], None] | None = None) -> str:
    """Publish ``bag``'s messages at ``rate`` x their recorded pace onto the mesh at ``port``, the first ``lead_s``
    [s] after the session opens (for joiners to find it; ``on_open()`` is called then: the CLI writes the run file
    there); returns a line saying what was played. ``stop`` (or SIGINT in the main thread) ends it early. Raises
    BagError."""
    import zenoh

    from common.zenoh_bus import ZenohBus, alive_key

    if not bag.records:
        raise BagError(f"{bag.path}: no messages to play")
    listen = [tcp("127.0.0.1", port + k) for k in range(len(PLACES))]
    try:
        bus = ZenohBus(WallClock(), "replay", robot=robot, listen=listen, connect=[])
    except BusError as e:
        raise BagError(f"cannot take the mesh places at ports {port}..{port + len(PLACES) - 1}: {e}") from None
    stop = stop or threading.Event()
    old = None
    if threading.current_thread() is threading.main_thread():
        old = signal.signal(signal.SIGINT, lambda *_a: stop.set())
    tokens = [bus.session.liveliness().declare_token(alive_key(robot, n))
              for n in sorted({r.sender for r in bag.records} & set(PLACES))]
    pubs: dict[str, zenoh.Publisher] = {}
    if on_open is not None:
        on_open()
    clock = WallClock()
    n = 0
    try:
        echo(f"replay: playing {len(bag.records)} messages of {bag.path} at {rate:g}x onto the mesh at port {port} "
             f"(robot {robot}); Ctrl-C stops")
        t_rec0, t_wall0 = bag.records[0].t, clock.now() + lead_s
        for r in bag.records:
            if stop.is_set():
                break
            pub = pubs.get(r.topic)
            if pub is None:
                pub = pubs[r.topic] = bus.session.declare_publisher(f"remanip/{robot}/{r.topic}", express=True)
            t = t_wall0 + (r.t - t_rec0) / rate
            while not stop.is_set() and t - clock.now() > 0.1:  # long gaps in slices: Ctrl-C stays prompt
                time.sleep(0.05)
            clock.sleep_until(t)
            pub.put(r.data)
            n += 1
        took = clock.now() - t_wall0
    finally:
        if old is not None:
            signal.signal(signal.SIGINT, old)
        for p in pubs.values():
            p.undeclare()
        for tok in tokens:
            tok.undeclare()
        bus.close()
    how = "stopped by Ctrl-C" if stop.is_set() and n < len(bag.records) else "end of the recording"
    return f"replay: {how}: {n} of {len(bag.records)} messages played in {max(took, 0.0):.1f} s"

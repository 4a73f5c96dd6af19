"""A TCP forwarding proxy that adds latency, for kernels without ``netem`` (like the one
the test machines run): every byte a connection carries, in each direction, is held for
``delay`` s (plus a seeded uniform jitter in ``[0, jitter]`` s) before it is passed on, in
order (a byte stream cannot be reordered; jitter stretches gaps, it never swaps bytes).

:meth:`~swarmftc.runtime.testbed.Testbed.delay` runs it in the switch namespace and points
each host's connections to the others at it with ``iptables`` DNAT rules, so the processes'
command lines (and any address Zenoh learns) stay those of a real network. Run by hand::

    python -m swarmftc.runtime.delay_proxy --route 10.9.0.254:9001=10.9.0.1:7447 \\
        --delay 0.02 [--jitter 0.005] [--seed 0] [--from WALL_TIME] [--until WALL_TIME]

``--from``/``--until`` bound the added delay in wall time (outside them bytes pass at once,
still in order). The proxy prints ``ready`` once every route listens.
"""

from __future__ import annotations

import argparse
import asyncio
import random
import sys
import time

CHUNK = 65536   # bytes read at a time


class Latency:
    """When a chunk read now may be passed on (wall-clock s): ``delay`` plus jitter inside
    ``[start, end)``, never before the chunk read before it on the same stream."""

    def __init__(self, delay: float, jitter: float = 0.0, seed: int = 0,
                 start: float | None = None, end: float | None = None):
        if delay < 0 or jitter < 0:
            raise ValueError(f"delay {delay} s, jitter {jitter} s: both must be >= 0")
        self.delay, self.jitter = delay, jitter
        self.start = -float("inf") if start is None else start
        self.end = float("inf") if end is None else end
        self.rng = random.Random(seed)

    def release(self, now: float, previous: float) -> float:
        added = 0.0
        if self.start <= now < self.end:
            added = self.delay + (self.rng.uniform(0.0, self.jitter) if self.jitter else 0.0)
        return max(now + added, previous)


async def _pump(reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                latency: Latency) -> None:
    """Copy ``reader`` to ``writer``, each chunk held until its release time."""
    queue: asyncio.Queue = asyncio.Queue()

    async def send() -> None:
        while True:
            when, chunk = await queue.get()
            if chunk is None:
                break
            wait = when - time.time()
            if wait > 0:
                await asyncio.sleep(wait)
            writer.write(chunk)
            await writer.drain()

    sender = asyncio.ensure_future(send())
    previous = 0.0
    try:
        while not sender.done():
            chunk = await reader.read(CHUNK)
            if not chunk:
                break
            previous = latency.release(time.time(), previous)
            queue.put_nowait((previous, chunk))
    except (ConnectionError, OSError):
        pass
    queue.put_nowait((0.0, None))
    try:
        await sender
    except (ConnectionError, OSError):
        pass
    try:
        writer.close()
    except (ConnectionError, OSError):
        pass


async def _serve(routes: list[tuple[str, int, str, int]], latency: Latency) -> None:
    async def handle(host: str, port: int, reader, writer) -> None:
        try:
            up_reader, up_writer = await asyncio.open_connection(host, port)
        except OSError:
            writer.close()
            return
        await asyncio.gather(_pump(reader, up_writer, latency),
                             _pump(up_reader, writer, latency))

    servers = []
    for lhost, lport, thost, tport in routes:
        servers.append(await asyncio.start_server(
            lambda r, w, h=thost, p=tport: handle(h, p, r, w), lhost, lport))
    print("ready", flush=True)
    await asyncio.gather(*(s.serve_forever() for s in servers))


def _route(text: str) -> tuple[str, int, str, int]:
    try:
        listen, target = text.split("=")
        lhost, lport = listen.rsplit(":", 1)
        thost, tport = target.rsplit(":", 1)
        return lhost, int(lport), thost, int(tport)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"route {text!r}: expected LISTEN_HOST:PORT=TARGET_HOST:PORT") from None


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m swarmftc.runtime.delay_proxy",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--route", type=_route, action="append", required=True)
    ap.add_argument("--delay", type=float, required=True, help="s added each way")
    ap.add_argument("--jitter", type=float, default=0.0, help="s, uniform, added")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--from", dest="start", type=float, default=None, help="wall time")
    ap.add_argument("--until", dest="end", type=float, default=None, help="wall time")
    args = ap.parse_args(argv)
    try:
        latency = Latency(args.delay, args.jitter, args.seed, args.start, args.end)
    except ValueError as exc:
        ap.error(str(exc))
    try:
        asyncio.run(_serve(args.route, latency))
    except KeyboardInterrupt:
        pass
    except OSError as exc:
        sys.exit(f"delay_proxy: {exc}")


if __name__ == "__main__":
    main()

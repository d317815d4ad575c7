#!/usr/bin/env python3
"""SSE followers for tools/sse_bench.sh (standard library only).

  sse_followers.py follow JOB N OUT BASE [BASE...]
      opens N streams of GET /v1/jobs/JOB/events, spread round robin over the BASE URLs
      (http://host:port) and over $FOLLOWER_PROCESSES processes (default 2), reads each
      until the job's terminal event, and writes OUT (JSON):
      for each follower its base, when its stream opened and, per event, the id and the
      time it arrived (unix seconds, time.time()).
  sse_followers.py report OUT APPENDED LABEL
      APPENDED: one "seq<TAB>unix seconds" line per stored event of the job (when the row was
      inserted, by the database's clock: the same machine's); prints one JSON line: delivery
      latency (arrival - append) p50/p99/max over the events appended after each follower's
      stream opened, deliveries per second, and the gaps found (ids not strictly +1 from the
      first, or no terminal event: must be 0).

A plain HTTP/1.1 client on asyncio streams (chunked transfer coding, the SSE fields `id`,
`event`, `data`); no dependency to install.
"""

import asyncio
import json
import multiprocessing
import os
import resource
import sys
import time
from urllib.parse import urlsplit

TERMINAL = ("succeeded", "failed", "cancelled")


async def follow(base, job, out):
    u = urlsplit(base)
    reader, writer = await asyncio.open_connection(u.hostname, u.port)
    writer.write(
        f"GET /v1/jobs/{job}/events HTTP/1.1\r\nHost: {u.netloc}\r\n"
        "Accept: text/event-stream\r\n\r\n".encode()
    )
    await writer.drain()
    head = await reader.readuntil(b"\r\n\r\n")
    if b" 200 " not in head.split(b"\r\n", 1)[0]:
        raise RuntimeError(f"{base}: {head[:80]!r}")
    chunked = b"transfer-encoding: chunked" in head.lower()
    out["opened"] = time.time()
    raw = b""  # bytes as they came (chunk framing included)
    text = b""  # the event stream itself
    event = {}
    ended = False
    while not ended:
        data = await reader.read(1 << 16)
        if not data:
            break
        now = time.time()
        if chunked:
            raw += data
            while True:
                end = raw.find(b"\r\n")
                if end < 0:
                    break
                n = int(raw[:end].split(b";")[0] or b"0", 16)
                if n == 0:
                    ended = True  # the last chunk: what came before it is still to read
                    break
                if len(raw) < end + 2 + n + 2:
                    break
                text += raw[end + 2 : end + 2 + n]
                raw = raw[end + 2 + n + 2 :]
        else:
            text += data
        while b"\n" in text:
            line, text = text.split(b"\n", 1)
            line = line.rstrip(b"\r").decode()
            if line == "":
                if "id" in event:
                    out["events"].append([int(event["id"]), now])
                    if event.get("event") == "state":
                        if json.loads(event.get("data", "{}")).get("state") in TERMINAL:
                            out["terminal"] = True
                            writer.close()
                            return
                event = {}
            elif line.startswith(":"):
                continue
            else:
                field, _, value = line.partition(":")
                event[field] = value[1:] if value.startswith(" ") else value
    writer.close()


async def follow_some(job, followers):
    # Connections opened 100 at a time, so that the listen queues do not overflow.
    tasks = []
    for i, f in enumerate(followers):
        tasks.append(asyncio.create_task(follow(f["base"], job, f)))
        if i % 100 == 99:
            await asyncio.sleep(0.01)
    results = await asyncio.gather(*tasks, return_exceptions=True)
    return [repr(r) for r in results if isinstance(r, Exception)]


def follow_part(job, followers, path):
    errors = asyncio.run(follow_some(job, followers))
    cpu = resource.getrusage(resource.RUSAGE_SELF)
    with open(path, "w") as fh:
        json.dump({"followers": followers, "errors": errors, "cpu_s": cpu.ru_utime + cpu.ru_stime}, fh)


def follow_all(job, n, bases, path, processes):
    followers = [
        {"base": bases[i % len(bases)], "opened": None, "events": [], "terminal": False}
        for i in range(n)
    ]
    parts = [followers[p::processes] for p in range(processes)]
    procs = []
    for p, part in enumerate(parts):
        proc = multiprocessing.Process(target=follow_part, args=(job, part, f"{path}.{p}"))
        proc.start()
        procs.append(proc)
    merged = {"followers": [], "errors": [], "client_cpu_s": 0.0}
    for p, proc in enumerate(procs):
        proc.join()
        with open(f"{path}.{p}") as fh:
            part = json.load(fh)
        merged["followers"] += part["followers"]
        merged["errors"] += part["errors"]
        merged["client_cpu_s"] += part["cpu_s"]
    with open(path, "w") as fh:
        json.dump(merged, fh)


def pct(sorted_values, p):
    if not sorted_values:
        return None
    return sorted_values[min(len(sorted_values) - 1, int(p / 100 * len(sorted_values)))]


def report(path, appended_path, label):
    with open(path) as fh:
        run = json.load(fh)
    appended = {}
    with open(appended_path) as fh:
        for line in fh:
            if line.strip():
                seq, at = line.split("\t")
                appended[int(seq)] = float(at)
    latencies = []
    gaps = 0
    deliveries = 0
    first_append, last_arrival = None, None
    for f in run["followers"]:
        ids = [e[0] for e in f["events"]]
        if not f["terminal"] or any(b != a + 1 for a, b in zip(ids, ids[1:])) or not ids or ids[0] != 1:
            gaps += 1
        deliveries += len(ids)
        for seq, arrived in f["events"]:
            at = appended.get(seq)
            if at is not None and f["opened"] is not None and at >= f["opened"]:
                latencies.append(arrived - at)
                first_append = at if first_append is None else min(first_append, at)
                last_arrival = arrived if last_arrival is None else max(last_arrival, arrived)
    latencies.sort()
    span = (last_arrival - first_append) if latencies else None
    live = len(latencies)
    ms = lambda v: None if v is None else round(v * 1000, 1)
    print(json.dumps({
        "setup": label,
        "followers": len(run["followers"]),
        "events": len(appended),
        "deliveries": deliveries,
        "live_deliveries": live,
        "latency_ms": {"p50": ms(pct(latencies, 50)), "p99": ms(pct(latencies, 99)), "max": ms(latencies[-1] if latencies else None)},
        "deliveries_per_s": round(live / span, 1) if span else None,
        "followers_with_a_gap": gaps,
        "client_cpu_s": round(run["client_cpu_s"], 1),
        "errors": run["errors"][:5],
    }))


def main():
    if sys.argv[1] == "follow":
        job, n, out, bases = sys.argv[2], int(sys.argv[3]), sys.argv[4], sys.argv[5:]
        follow_all(job, n, bases, out, int(os.environ.get("FOLLOWER_PROCESSES", "2")))
    elif sys.argv[1] == "report":
        report(sys.argv[2], sys.argv[3], sys.argv[4])
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main()

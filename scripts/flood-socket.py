#!/usr/bin/env python3
"""Connect/close flood against a running sescd (issue 12): opens and closes connections to its
socket from several threads and prints the daemon's VmRSS before, after, and some seconds after.

    scripts/flood-socket.py SOCKET PID [--seconds 10] [--threads 4] [--settle 5]
"""
import argparse
import socket
import threading
import time


def rss_kib(pid):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise SystemExit(f"no VmRSS for pid {pid}")


def flood(path, seconds, counts, i):
    end = time.monotonic() + seconds
    n = 0
    while time.monotonic() < end:
        s = socket.socket(socket.AF_UNIX)
        try:
            s.connect(path)
        except OSError:
            pass
        s.close()
        n += 1
    counts[i] = n


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("socket")
    p.add_argument("pid", type=int)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--threads", type=int, default=4)
    p.add_argument("--settle", type=float, default=5.0)
    a = p.parse_args()
    before = rss_kib(a.pid)
    counts = [0] * a.threads
    threads = [threading.Thread(target=flood, args=(a.socket, a.seconds, counts, i))
               for i in range(a.threads)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    after = rss_kib(a.pid)
    time.sleep(a.settle)
    settled = rss_kib(a.pid)
    n = sum(counts)
    print(f"{n} connections in {a.seconds:g} s ({n / a.seconds:,.0f}/s): VmRSS {before} KiB "
          f"before, {after} KiB after, {settled} KiB {a.settle:g} s later")


if __name__ == "__main__":
    main()

"""Benchmark: what a message of the link costs each site, per period: checking and decoding the
newest state (the layout cache of :mod:`bilateral.runtime.fields`) and encoding one.

The message is a chapter-4 leader state (the 16 fields the follower site's VIC needs: the
task-space and joint terms of the 3-DoF arm, 759 bytes), tagged and sealed as on the link.

* ``this``: :func:`~bilateral.runtime.wire.decode` of the state (header, HMAC tag, body) with the
  layout of an earlier one kept, what every period after the first costs;
* ``full_parse``: the same with the layouts forgotten before each call: what the first message of
  a layout costs, the body parsed field by field with every size check and its layout kept (before
  the cache, every period cost that parse without the keeping);
* ``encode_us`` and ``encode_fresh_us``: :func:`~bilateral.runtime.wire.encode` of the state with
  the field headers kept, and with them forgotten before each call.

Alternating blocks, so that a change of the machine's load meets both; read the ratios.

Run: ``bilateral bench wire`` or ``python benchmarks/bench_wire.py``.
"""

from __future__ import annotations

import json
import time

import numpy as np

from bilateral.experiments.ch4.sites import TERMS
from bilateral.experiments.result import machine_info, timing_summary
from bilateral.runtime import wire
from bilateral.runtime.wire import Kind, decode, encode, session_id_hash

BLOCKS, N = 5, 2000
KEY, SESSION = bytes(range(32)), session_id_hash("bench")


def payload() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    out = {k: rng.standard_normal((3, 3) if k in ("H", "J", "H_q", "D") else 3) for k in TERMS}
    out.update(U=np.array(0.1), f_h=np.zeros(3), E=np.array(0.1), E_port=np.array(0.1))
    return out


def timed(fn, n: int, forget=None) -> list[float]:
    out = []
    perf = time.perf_counter
    for _ in range(n):
        if forget is not None:
            forget()
        t0 = perf()
        fn()
        out.append((perf() - t0) * 1e6)
    return out


def run() -> dict:
    p = payload()
    data = encode(KEY, kind=Kind.STATE, sender="leader", session=SESSION, seq=1, wall_ns=1, t=0.0, payload=p)

    def dec() -> None:
        decode(data, KEY, session=SESSION, sender="leader")

    def enc() -> None:
        encode(KEY, kind=Kind.STATE, sender="leader", session=SESSION, seq=1, wall_ns=1, t=0.0, payload=p)

    times: dict[str, list[float]] = {"this": [], "full": [], "enc": [], "enc_fresh": []}
    dec()
    for _ in range(BLOCKS):
        times["this"] += timed(dec, N)
        times["full"] += timed(dec, N, wire.LAYOUTS._layouts.clear)
        times["enc"] += timed(enc, N)
        times["enc_fresh"] += timed(enc, N, wire._HEADS.clear)
    s = {k: timing_summary(np.array(v)) for k, v in times.items()}
    return {
        "name": "wire",
        "machine": machine_info(),
        "message_bytes": len(data),
        "n_fields": len(p),
        "step_time_us": s["this"],
        "baselines": {"full_parse": s["full"]},
        "ratio_to_baseline": {"full_parse": s["full"]["median"] / s["this"]["median"]},
        "encode_us": s["enc"],
        "encode_fresh_us": s["enc_fresh"],
        "encode_ratio": s["enc_fresh"]["median"] / s["enc"]["median"],
    }


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))

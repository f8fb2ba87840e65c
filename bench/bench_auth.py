"""Cost per frame of the contract's protection modes: plain E2E (session CRC) vs authenticated.

For one BenchFeedback frame (the 1 kHz stream), batch-averaged per frame (``per_batch`` calls per
timed batch from Python, ``n_batches`` batches; distribution over batches):

* ``plain_protect``: ``E2ESender.pack`` (encode + alive counter + CRC under the session);
* ``plain_check``: ``E2EReceiver.check`` (CRC, counter, second-sender detector, ranges);
* ``auth_protect``: ``Authenticator.protect`` on the packed PDU (HMAC-SHA256, 64-bit MAC, FV);
* ``auth_verify``: ``Authenticator.verify`` (FV rebuild and freshness, MAC compare);
* ``auth_total_tx`` / ``auth_total_rx``: plain + authenticated, what a node pays per frame.

The added bytes: an authenticated frame is a 20-byte CAN FD frame instead of 8 bytes (on a
real CAN FD bus at 500 kbit/s arbitration / 2 Mbit/s data that is about 60 us more bus time per
frame; on the host's buses here, memory copies only).

    python bench/bench_auth.py [--quick]
"""

from __future__ import annotations

import sys
from typing import Any

from hil.link.auth import Authenticator
from hil.link.contract import load_contract

import _timing as T  # noqa: N812

SESSION = 0x5E55_1011
KEY = bytes(range(32))


def _cases(per_batch: int) -> dict[str, Any]:
    contract = load_contract()
    fb = contract.feedback
    tx = fb.sender_state(SESSION)
    rx = contract.host_receiver(session=SESSION)
    signer, verifier = Authenticator(KEY, contract), Authenticator(KEY, contract)
    signer.set_session(SESSION)
    verifier.set_session(SESSION)
    fid = fb.frame_id
    pdus = [tx.pack(k, 150.0 + 0.01 * k, 12.0) for k in range(per_batch)]
    # fresh frames for every verify batch: freshness must go up (pre-built per batch below)
    secured = [signer.protect(fid, p) for p in pdus]

    def plain_protect() -> None:
        for k in range(per_batch):
            tx.pack(k, 150.0, 12.0)

    def plain_check() -> None:
        rx.reset()
        for p in pdus:
            rx.check(fid, p)

    def auth_protect() -> None:
        for p in pdus:
            signer.protect(fid, p)

    def auth_verify() -> None:
        verifier.set_session(SESSION)  # freshness restarts: the same frames verify again
        for s in secured:
            verifier.verify(fid, s)

    return {"plain_protect": plain_protect, "plain_check": plain_check,
            "auth_protect": auth_protect, "auth_verify": auth_verify}


def main() -> int:
    args = T.parser(__doc__.splitlines()[0]).parse_args()
    meta = T.run_meta()
    n_batches, per_batch = (30, 500) if args.quick else (200, 2000)
    results: dict[str, Any] = {"quick": args.quick, "n_batches": n_batches,
                               "per_batch": per_batch, "frame": "BenchFeedback",
                               "mac": "HMAC-SHA256 truncated to 64 bit", "fv_bits_sent": 32,
                               "frame_bytes": {"plain": 8, "auth": 20}}
    for name, fn in _cases(per_batch).items():
        load = T.loadavg()
        results[name] = T.figure(T.time_batches(fn, n_batches, per_batch), load,
                                 kind="per frame, batch-averaged")
        s = results[name]["us"]
        print(f"  {name:<14} p50 {s['p50']:.2f} us  p99 {s['p99']:.2f} us  (load {load[0]})")
    p50 = {k: results[k]["us"]["p50"] for k in ("plain_protect", "plain_check", "auth_protect",
                                                "auth_verify")}
    results["auth_total_tx_p50_us"] = p50["plain_protect"] + p50["auth_protect"]
    results["auth_total_rx_p50_us"] = p50["plain_check"] + p50["auth_verify"]
    results["auth_overhead_p50_us"] = {"tx": p50["auth_protect"], "rx": p50["auth_verify"]}
    print(f"  per frame p50: plain tx {p50['plain_protect']:.2f} / rx {p50['plain_check']:.2f} us"
          f"; authenticated tx {results['auth_total_tx_p50_us']:.2f} / rx "
          f"{results['auth_total_rx_p50_us']:.2f} us")
    T.write_result(T.result_path("auth", args.quick, args.out), meta, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""An export whose formats the daemon cannot write is refused at its header, before its
payload is read (PROTOCOL.md section 2): a 500 MB request naming "nope", or "csv" for a SOMA
skeleton, gets unsupported_format while not one payload byte has been sent, nothing of it is
stored or reserved, and the payload sent afterwards is read and dropped with the
connection kept in step for the next frame."""
import json
import struct

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_header_refusal")

HALF_GB = 500 * 1000 * 1000
ROT_FRAME = 30 * 9 * 4  # one frame of somaskel30 global_rot_mats, <f4


def big_header(**fields):
    """An export header whose arrays cover about 500 MB of payload, and that length."""
    frames = HALF_GB // ROT_FRAME
    hdr = {"op": "export", "output": "refused/big", "id": "big"}
    hdr.update(fields)
    hdr["arrays"] = {"global_rot_mats": {"dtype": "<f4", "shape": [frames, 30, 3, 3],
                                         "offset": 0}}
    return hdr, frames * ROT_FRAME


def send_header_only(conn, hdr, payload_len):
    hb = json.dumps(hdr).encode()
    conn.send(kxtest.MAGIC + struct.pack("<IQ", len(hb), payload_len) + hb)


def refused_before_payload(d, want_in_message, **fields):
    before = kxtest.snapshot(d.root)
    hdr, plen = big_header(**fields)
    check(plen >= HALF_GB - ROT_FRAME, "the request describes %d bytes", plen)
    with d.connect(timeout=30) as conn:
        send_header_only(conn, hdr, plen)
        # No payload byte has been sent: a daemon waiting for it would never answer (the
        # socket's timeout would fail the test), so an answer means it did not wait.
        reply = conn.recv_reply()
        log("reply with 0 of %d payload bytes sent: %s" % (plen, reply))
        code, msg = kxtest.reply_error(reply)
        check_equal(code, "unsupported_format", "the code")
        check(want_in_message in msg, "message %r lacks %r", msg, want_in_message)
        check_equal(reply.get("id"), "big", "the id echoed")
        st = d.stats()
        check_equal(st.get("inflight_bytes"), 0, "budget reserved for the refused request")
        discarded = st.get("discarded_bytes", 0)
        # part of the payload: read and dropped, never stored
        chunk = b"\0" * (4 << 20)
        conn.send(chunk)
        kxtest.stats_when(d, lambda s: s.get("discarded_bytes", 0) >= discarded + len(chunk),
                          "the payload bytes sent to be dropped")
        check_equal(d.stats().get("inflight_bytes"), 0, "budget after part of the payload")
    diff = kxtest.tree_diff(before, kxtest.snapshot(d.root))
    check(not diff, "the output root changed: %s", diff)


@R.test
def test_unknown_format_refused_at_header(d):
    """formats ["nope"] on 500 MB: unsupported_format before the payload is sent"""
    refused_before_payload(d, "'nope' is not a known format", skeleton="somaskel30",
                           formats=["nope"])


@R.test
def test_format_the_skeleton_lacks_refused_at_header(d):
    """formats ["csv"] on a SOMA skeleton, 500 MB: unsupported_format before the payload"""
    refused_before_payload(d, "'csv' is not supported for somaskel30", skeleton="somaskel30",
                           formats=["csv"])


@R.test
def test_model_only_skeleton_judged_at_header(d):
    """a SOMA model without skeleton: the joint count settles somaskel30, csv refused"""
    refused_before_payload(d, "'csv' is not supported for somaskel30",
                           model="Kimodo-SOMA-RP-v1", formats=["npz", "csv"])


@R.test
def test_connection_in_step_after_the_payload(d):
    """after the refusal the whole payload is read and dropped; the next frame is served"""
    a = kxtest.clip(kxtest.load_example("soma-01_single_text_prompt"), 10)
    hdr, payload = kxtest.export_request(a, skeleton="somaskel30", output="refused/small",
                                         formats=["bvh", "csv"], id="small")
    with d.connect(timeout=30) as conn:
        send_header_only(conn, hdr, len(payload))
        reply = conn.recv_reply()
        check_equal(kxtest.reply_error(reply)[0], "unsupported_format", "the code")
        conn.send(payload)  # the rest of the refused frame
        r = conn.request({"op": "ping", "id": "after"})
        check(r.get("ok") is True and r.get("id") == "after", "ping after the refused frame: %s",
              r)
        r = conn.export(a, skeleton="somaskel30", output="refused/then", formats=["npz"])
        check(r.get("ok") is True, "export after the refused frame: %s", r)
        log("the same connection served a ping and an export: %s" % r["paths"])


if __name__ == "__main__":
    raise SystemExit(R.run_with_daemon())

"""KXP1 framing (PROTOCOL.md section 1): the 16-byte prefix, header encoding, and an
incremental reader that cuts replies out of whatever bytes arrive."""
import json
import struct
from collections import deque

from .errors import InvalidRequestError, ProtocolError

MAGIC = b"KXP1"
PREFIX = struct.Struct("<4sIQ")
PREFIX_LEN = PREFIX.size  # 16

# Replies are small JSON objects (the largest: stats, a big batch's path list). Payloads
# are never expected in replies; they are tolerated and dropped, as the C client does.
MAX_REPLY_HEADER = 64 << 20
MAX_REPLY_PAYLOAD = 16 << 20
UINT32_MAX = 0xFFFFFFFF


def encode_header(header):
    """A header dict as compact UTF-8 JSON. NaN/Inf and text that is not valid Unicode
    cannot travel as JSON: InvalidRequestError (bad_request), nothing sent."""
    try:
        text = json.dumps(header, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
        data = text.encode("utf-8")
    except ValueError as e:  # NaN/Inf; UnicodeEncodeError (lone surrogates) is a ValueError
        raise InvalidRequestError("bad_request", "header: %s" % e) from None
    except TypeError as e:
        raise InvalidRequestError("bad_request", "header: %s" % e) from None
    return data


def prefix(header_len, payload_len):
    if header_len > UINT32_MAX:
        raise InvalidRequestError("too_large", "header: %d bytes do not fit a KXP1 frame"
                                  % header_len)
    return PREFIX.pack(MAGIC, header_len, payload_len)


def frame(header_bytes, payload_len=0):
    """Prefix + header as one bytes object (the payload follows separately)."""
    return prefix(len(header_bytes), payload_len) + header_bytes


class ReplyReader:
    """Feed it received bytes; complete replies (dicts) collect in `replies`."""

    def __init__(self):
        self.buf = bytearray()
        self.replies = deque()

    def pending(self):
        """Bytes of a reply started but not complete."""
        return len(self.buf)

    def feed(self, data):
        self.buf += data
        buf = self.buf
        pos = 0
        while len(buf) - pos >= 4:
            if buf[pos:pos + 4] != MAGIC:
                raise ProtocolError("reply: bad magic %s, expected \"KXP1\""
                                    % bytes(buf[pos:pos + 4]).hex(" "))
            if len(buf) - pos < PREFIX_LEN:
                break
            _, hlen, plen = PREFIX.unpack_from(buf, pos)
            if hlen == 0 or hlen > MAX_REPLY_HEADER:
                raise ProtocolError("reply: header_len %d" % hlen)
            if plen > MAX_REPLY_PAYLOAD:
                raise ProtocolError("reply: payload_len %d" % plen)
            end = pos + PREFIX_LEN + hlen + plen
            if len(buf) < end:
                break
            raw = bytes(buf[pos + PREFIX_LEN:pos + PREFIX_LEN + hlen])
            self.replies.append(parse_reply(raw))
            pos = end
        if pos:
            del buf[:pos]


def parse_reply(raw):
    try:
        reply = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as e:
        raise ProtocolError("reply: header is not JSON: %s" % e) from None
    if not isinstance(reply, dict) or not isinstance(reply.get("ok"), bool):
        raise ProtocolError("reply: not an object with a boolean \"ok\": %.200s"
                            % raw.decode("utf-8", "replace"))
    return reply

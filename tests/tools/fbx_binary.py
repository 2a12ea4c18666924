"""A small reader and writer of binary FBX 7.x record trees (standard library only), for the
tests: to check what the real tools do not (ids, counts, connections) and to write
mutated copies of our files that Blender and Assimp must then reject or read wrongly.

Layout (as the Blender FBX add-on describes it): a 27-byte header ("Kaydara FBX Binary  ",
0x00 0x1a 0x00, uint32 version), records, a 13-byte null record, then a footer kept as
bytes. A record: uint32 end offset, uint32 property count, uint32 property bytes, uint8
name length, name, properties, children closed by a null record."""
import struct
import zlib

MAGIC = b"Kaydara FBX Binary  \x00\x1a\x00"
SCALARS = {b"C": "<?", b"Y": "<h", b"I": "<i", b"L": "<q", b"F": "<f", b"D": "<d"}
ARRAYS = {b"b": "?", b"i": "i", b"l": "q", b"f": "f", b"d": "d"}
ALWAYS_NULL = {"AnimationStack", "AnimationLayer"}


class Node:
    def __init__(self, name, props, children):
        self.name, self.props, self.children = name, props, children

    def find(self, name):
        return [c for c in self.children if c.name == name]

    def first(self, name):
        hits = self.find(name)
        return hits[0] if hits else None

    def __repr__(self):
        return "Node(%s, %s, %d children)" % (self.name, [t for t, _ in self.props],
                                              len(self.children))


def _read_prop(data, pos):
    t = data[pos:pos + 1]
    pos += 1
    if t in SCALARS:
        fmt = SCALARS[t]
        return (t, struct.unpack_from(fmt, data, pos)[0]), pos + struct.calcsize(fmt)
    if t in (b"S", b"R"):
        n = struct.unpack_from("<I", data, pos)[0]
        return (t, bytes(data[pos + 4:pos + 4 + n])), pos + 4 + n
    if t in ARRAYS:
        count, enc, clen = struct.unpack_from("<III", data, pos)
        raw = bytes(data[pos + 12:pos + 12 + clen])
        if enc == 1:
            raw = zlib.decompress(raw)
        elif enc != 0:
            raise ValueError("array encoding %d at %d" % (enc, pos))
        fmt = "<%d%s" % (count, ARRAYS[t])
        if struct.calcsize(fmt) != len(raw):
            raise ValueError("array of %d %s holds %d bytes" % (count, t, len(raw)))
        return (t, list(struct.unpack(fmt, raw))), pos + 12 + clen
    raise ValueError("property type %r at %d" % (t, pos - 1))


def _read_node(data, pos):
    end, nprops, plen, nlen = struct.unpack_from("<IIIB", data, pos)
    if end == 0:
        return None, pos + 13
    name = bytes(data[pos + 13:pos + 13 + nlen]).decode()
    p = pos + 13 + nlen
    props, start = [], p
    for _ in range(nprops):
        v, p = _read_prop(data, p)
        props.append(v)
    if p - start != plen:
        raise ValueError("%s: properties hold %d bytes, record says %d" % (name, p - start, plen))
    children = []
    while p < end:
        child, p = _read_node(data, p)
        if child is None:
            break
        children.append(child)
    if p != end:
        raise ValueError("%s: ends at %d, record says %d" % (name, p, end))
    return Node(name, props, children), end


def parse(data):
    """(version, top-level nodes, footer: the bytes after the top level's null record)."""
    if data[:23] != MAGIC:
        raise ValueError("not a binary FBX")
    version = struct.unpack_from("<I", data, 23)[0]
    pos, nodes = 27, []
    while True:
        node, pos = _read_node(data, pos)
        if node is None:
            break
        nodes.append(node)
    return version, nodes, bytes(data[pos:])


def _prop_bytes(t, v):
    if t in SCALARS:
        return t + struct.pack(SCALARS[t], v)
    if t in (b"S", b"R"):
        return t + struct.pack("<I", len(v)) + v
    raw = struct.pack("<%d%s" % (len(v), ARRAYS[t]), *v)
    enc = 1 if len(raw) > 128 else 0
    body = zlib.compress(raw) if enc else raw
    return t + struct.pack("<III", len(v), enc, len(body)) + body


def _write_node(node, offset):
    props = b"".join(_prop_bytes(t, v) for t, v in node.props)
    name = node.name.encode()
    body = bytearray()
    pos = offset + 13 + len(name) + len(props)
    for c in node.children:
        b = _write_node(c, pos)
        body += b
        pos += len(b)
    if node.children or not node.props or node.name in ALWAYS_NULL:
        body += b"\x00" * 13
        pos += 13
    head = struct.pack("<IIIB", pos, len(node.props), len(props), len(name))
    return head + name + props + bytes(body)


def write(version, nodes, footer):
    out = bytearray(MAGIC + struct.pack("<I", version))
    for n in nodes:
        out += _write_node(n, len(out))
    out += b"\x00" * 13
    # the footer: a 20-byte id, zeros to the next 16-byte boundary (16 when on one), then
    # the version, 120 zeros and a 16-byte tail
    out += footer[:20]
    pad = -len(out) % 16
    return bytes(out + b"\x00" * (pad or 16) + footer[-140:])


def objects_by_id(nodes):
    objs = next(n for n in nodes if n.name == "Objects")
    return {o.props[0][1]: o for o in objs.children}


def name_of(obj):
    """The name part of an object's "name\\x00\\x01Class" string."""
    return obj.props[1][1].split(b"\x00\x01")[0].decode()

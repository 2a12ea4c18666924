#!/usr/bin/env python3
"""The layers hold: every project #include resolves under its own layer's root or a layer
below, the engine names its headers by path, header guards and base names are unique, no
two modules include or call each other in a circle, and every header compiles alone and
with all the others in either order.

    python3 scripts/check_layers.py [--build DIR] [SOURCE_DIR]

The layers, each allowed what is listed (its own root first):
  common   proto/common         -> common
  engine   daemon/engine        -> engine, common
  proto    proto/*.[ch]         -> proto, common
  service  daemon/*.[ch]        -> service, engine, proto, common
  client   client/ (library)    -> client, proto, common
  cli      client/ (the CLI)    -> cli, client, engine, proto, common
With --build, the object files there give the call graph (nm): a source file that calls
into another one that calls back, directly or through others, is a circle (a table of
function pointers counts as calls). Exit 1 with every finding listed.
"""
import argparse
import os
import re
import subprocess
import sys
import tempfile

# The connection's state files are one documented unit (daemon/conn_internal.h).
CIRCLE_UNITS = [{"daemon/conn", "daemon/conn_reply", "daemon/dispatch", "daemon/timeouts",
                 "daemon/tls"}]
CLI_FILES = {"cli", "cli_args", "cli_connect", "cli_usage", "convert", "convert_s3", "convert_walk",
             "format_flags", "import_flags",
             "list_options",
             "progress", "push_each", "push_batch"}
ALLOWED = {"common": {"common"}, "engine": {"engine", "common"}, "proto": {"proto", "common"},
           "service": {"service", "engine", "proto", "common"},
           "client": {"client", "proto", "common"},
           "cli": {"cli", "client", "engine", "proto", "common"}}
INCLUDE = re.compile(r'^\s*#\s*include\s*"([^"]+)"', re.M)


def layer_of(rel):
    if rel.startswith("proto/common/"):
        return "common"
    if rel.startswith("daemon/engine/"):
        return "engine"
    if rel.startswith("proto/"):
        return "proto"
    if rel.startswith("daemon/"):
        return "service"
    if rel.startswith("client/"):
        stem = os.path.splitext(os.path.basename(rel))[0]
        return "cli" if stem in CLI_FILES else "client"
    return None


def roots(src):
    """Include root of each layer (the CLI's are the client's)."""
    return {"common": os.path.join(src, "proto"), "engine": os.path.join(src, "daemon", "engine"),
            "proto": os.path.join(src, "proto"), "service": os.path.join(src, "daemon"),
            "client": os.path.join(src, "client"), "cli": os.path.join(src, "client")}


def sources(src):
    out = []
    for top in ("daemon", "proto", "client"):
        for dp, _, fs in os.walk(os.path.join(src, top)):
            for f in fs:
                if f.endswith((".c", ".h")):
                    out.append(os.path.relpath(os.path.join(dp, f), src))
    return sorted(out)


def resolve(src, rel, name, rts):
    """The file an include names, and the layer whose root found it."""
    here = os.path.join(src, os.path.dirname(rel), name)
    if os.path.isfile(here):
        return os.path.relpath(here, src)
    for lay in ALLOWED[layer_of(rel)]:
        p = os.path.join(rts[lay], name)
        if os.path.isfile(p):
            return os.path.relpath(p, src)
    return None


def module(rel):
    return os.path.splitext(rel)[0]


def circles(edges):
    """Strongly connected components of more than one module (Tarjan), minus the units."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]
    sys.setrecursionlimit(10000)

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1 and not any(comp <= u for u in CIRCLE_UNITS):
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def call_graph(build):
    """module -> modules it calls, from the object files' symbols."""
    objs = []
    for dp, _, fs in os.walk(os.path.join(build, "CMakeFiles")):
        # kx_export_* and the modules compile again what kxclient and kxcore hold;
        # kxcore_nos3's and kxclient_notls's loaders stand in for the code they load
        if os.path.basename(dp) == "CMakeFiles" or any(
                x in dp for x in ("kx_export_", "kx_s3_module", "kxcore_nos3", "kx_tls_module",
                                  "kxclient_notls")):
            continue
        for f in fs:
            if f.endswith(".c.o") and any(x in dp for x in (
                    "kxcore", "kxengine", "kxcommon", "kxproto", "kxservice", "kxclient",
                    "kimodo-export")):
                objs.append(os.path.join(dp, f))
    defined, used = {}, {}
    for o in objs:
        m = re.search(r"\.dir/(.*)\.c\.o$", o)
        if not m:
            continue
        mod = m.group(1)
        out = subprocess.run(["nm", "-P", o], stdout=subprocess.PIPE, text=True).stdout
        for line in out.splitlines():
            parts = line.split()
            if len(parts) < 2:
                continue
            sym, kind = parts[0], parts[1]
            if kind == "U":
                used.setdefault(mod, set()).add(sym)
            elif kind in "TDBR":
                defined[sym] = mod
    edges = {}
    for mod, syms in used.items():
        for s in syms:
            d = defined.get(s)
            if d and d != mod:
                edges.setdefault(mod, set()).add(d)
    return edges


def compile_probe(src, headers, rts, cc):
    """Each header alone, then all of them in order and reversed, as a service file."""
    flags = ["-fsyntax-only", "-std=gnu11", "-D_GNU_SOURCE", "-Wall", "-Wextra", "-Werror"]
    flags += ["-I" + rts[l] for l in ("service", "engine", "proto", "client")]
    flags += ["-I/usr/include/cjson"]
    bad = []
    with tempfile.TemporaryDirectory() as tmp:
        def ok(names, what):
            p = os.path.join(tmp, "probe.c")
            with open(p, "w") as f:
                for n in names:
                    f.write('#include "%s"\n' % os.path.join(src, n))
                f.write("int kx_probe(void);\nint kx_probe(void) { return 0; }\n")
            r = subprocess.run([cc] + flags + [p], stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
            if r.returncode != 0:
                bad.append("%s does not compile:\n%s" % (what, r.stdout[:2000]))
        for h in headers:
            ok([h], h + " alone")
        ok(headers, "every header in order")
        ok(list(reversed(headers)), "every header in reverse order")
    return bad


def options_headers(src, files, rts, cc):
    """gcc -H of every service file: at most one header named like options."""
    flags = ["-fsyntax-only", "-H", "-std=gnu11", "-D_GNU_SOURCE", "-I/usr/include/cjson"]
    flags += ["-I" + rts[l] for l in ("service", "engine", "proto")]
    bad = []
    for rel in files:
        if layer_of(rel) != "service" or not rel.endswith(".c"):
            continue
        r = subprocess.run([cc] + flags + [os.path.join(src, rel)], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
        seen = {l.split()[-1] for l in r.stderr.splitlines()
                if l.startswith(".") and "options" in os.path.basename(l.split()[-1])}
        if len(seen) > 1:
            bad.append("%s reads %d options headers: %s" % (rel, len(seen), ", ".join(sorted(seen))))
    return bad


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build")
    ap.add_argument("--cc", default=os.environ.get("CC", "cc"))
    ap.add_argument("src", nargs="?", default=os.path.join(os.path.dirname(__file__), ".."))
    a = ap.parse_args()
    src = os.path.abspath(a.src)
    rts = roots(src)
    files = sources(src)
    bad = []
    guards, bases, edges = {}, {}, {}
    for rel in files:
        lay = layer_of(rel)
        with open(os.path.join(src, rel)) as f:
            text = f.read()
        for name in INCLUDE.findall(text):
            target = resolve(src, rel, name, rts)
            if target is None:
                bad.append("%s: #include \"%s\" is not under a root %s may use (%s)"
                           % (rel, name, lay, ", ".join(sorted(ALLOWED[lay]))))
                continue
            if layer_of(target) not in ALLOWED[lay]:  # roots shared by two layers (proto/)
                bad.append("%s: #include \"%s\" reaches %s, of the %s layer, which %s may not "
                           "use" % (rel, name, target, layer_of(target), lay))
            if lay == "engine" and "/" not in name:
                bad.append("%s: #include \"%s\" by a bare name; name it by its path under "
                           "daemon/engine" % (rel, name))
            if rel.endswith(".h") and target != rel:
                edges.setdefault(rel, set()).add(target)
        if rel.endswith(".h"):
            m = re.search(r"^#ifndef (\w+)\s*\n#define \1\b", text, re.M)
            if not m:
                bad.append("%s: no include guard" % rel)
            else:
                if m.group(1) in guards:
                    bad.append("%s and %s share the guard %s" % (guards[m.group(1)], rel,
                                                                   m.group(1)))
                guards[m.group(1)] = rel
            b = os.path.basename(rel)
            if b in bases and layer_of(bases[b]) != lay:
                bad.append("%s and %s share a base name across layers" % (bases[b], rel))
            bases[b] = rel
    # headers that include each other (their guards would hide it)
    for c in circles(edges):
        bad.append("headers include each other in a circle: " + " -> ".join(c))
    n_calls = 0
    if a.build:
        calls = call_graph(os.path.abspath(a.build))
        n_calls = sum(len(v) for v in calls.values())
        for c in circles(calls):
            bad.append("modules call each other in a circle: " + " -> ".join(c))
    headers = [r for r in files if r.endswith(".h")]
    bad += compile_probe(src, headers, rts, a.cc)
    bad += options_headers(src, files, rts, a.cc)
    for b in bad:
        print("check_layers: " + b)
    print("check_layers: %d files, %d headers, %d header includes, %d call edges: %s"
          % (len(files), len(headers), sum(len(v) for v in edges.values()), n_calls,
             "%d findings" % len(bad) if bad else "the layers hold"))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

"""Everything that restates the option tables agrees with them. The format table (formats
and their options, daemon/engine/export/formats.c) and the request-option table
(proto/reqopts.c) come from `kimodo-export --list-options`; held to them here: the CLI
flags of push and convert (--help), the man pages (kimodo-export --man, kimodo-exportd
--man), the bash completion, the Python client's option list, PROTOCOL.md's request table
and the .deb description's format list. A new option or format that misses one of them
fails here, naming it."""
import json
import os
import re
import subprocess
import sys

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_option_tables")
SOURCE = kxtest.SOURCE


def tables():
    r = kxtest.run_cli(["--list-options"], quiet=True)
    check_equal(r.rc, 0, "kimodo-export --list-options exit status")
    t = json.loads(r.out)
    check(t["formats"] and t["format_options"] and t["request_options"], "empty tables: %s", t)
    return t


def read(rel):
    with open(os.path.join(SOURCE, rel), encoding="utf-8") as f:
        return f.read()


def flag(name, neg=False):
    return "--" + ("no-" if neg else "") + name.replace("_", "-")


def implemented(t):
    return [f["name"] for f in t["formats"] if f["implemented"]]


def run(argv):
    p = subprocess.run(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, timeout=60)
    check_equal(p.returncode, 0, "exit status of %s" % argv)
    return p.stdout.decode()


def fixed_keys_help():
    return ("skeleton", "model", "output", "formats", "arrays")


@R.test
def test_cli_flags():
    """push --help and convert --help list every flag the tables give them"""
    t = tables()
    helps = {cmd: kxtest.run_cli([cmd, "--help"], quiet=True).out for cmd in ("push", "convert")}
    for cmd in ("push", "convert"):
        text = helps[cmd]
        at = text.find("request options (")
        check(at >= 0, "%s --help has no request options section", cmd)
        body = []
        for line in text[at:].splitlines()[1:]:
            if not line.startswith(" "):
                break
            body.append(line)
        listed = set(re.findall(r"^  (--[\w-]+)", "\n".join(body), re.M))
        want = set(flag(o["name"]) for o in t["request_options"] if cmd in o["commands"])
        check_equal(listed, want, "%s --help request options" % cmd)
        for o in t["request_options"]:  # each flag parses as its row says
            if cmd in o["commands"] and o["type"] == "bool":
                check(flag(o["name"], True) in "\n".join(body), "%s --help lacks %s", cmd,
                      flag(o["name"], True))
    for o in t["format_options"]:
        for cmd in ("push", "convert"):
            check(flag(o["name"]) in helps[cmd], "%s --help lacks %s", cmd, flag(o["name"]))
    # the flags do what the rows say: a value outside a rate's range is refused by name
    for o in t["request_options"]:
        if o["type"] == "number" and "push" in o["commands"]:
            r = kxtest.run_cli(["push", "--socket", "/nonexistent", "--skeleton", "somaskel30",
                                "-o", "x", flag(o["name"]), str(o["max"] * 2), "f.npz"])
            check(r.rc == 1 and "%g" % o["max"] in r.err and flag(o["name"]) in r.err,
                  "%s %g: %r", flag(o["name"]), o["max"] * 2, r.err)
    log("push and convert flags: %d request options, %d format options"
        % (len(t["request_options"]), len(t["format_options"])))


@R.test
def test_man_pages():
    """kimodo-export --man has every flag in its option sections; kimodo-exportd --man
    every format"""
    t = tables()
    man = kxtest.run_cli(["--man"], quiet=True).out.replace("\\-", "-")
    for sec, cmd in (("REQUEST OPTIONS (push, push --each)", "push"),
                     ("REQUEST OPTIONS (convert)", "convert")):
        at = man.find(sec)
        check(at >= 0, "kimodo-export.1 lacks the section %s", sec)
        body = man[at:man.find(".SH", at + 1)]
        for o in t["request_options"]:
            check((flag(o["name"]) in body) == (cmd in o["commands"]),
                  "kimodo-export.1 %s: %s vs the table's %s", sec, flag(o["name"]),
                  o["commands"])
    at = man.find("FORMAT OPTIONS")
    body = man[at:man.find(".SH", at + 1)]
    for o in t["format_options"]:
        check(flag(o["name"]) in body, "kimodo-export.1 FORMAT OPTIONS lacks %s",
              flag(o["name"]))
    dman = run([kxtest.DAEMON, "--man"]).replace("\\-", "-")
    name_line = dman[dman.find(".SH NAME"):dman.find(".SH SYNOPSIS")]
    desc = dman[dman.find(".SH DESCRIPTION"):dman.find(".SH OPTIONS")]
    fmts = dman[dman.find(".SH FORMATS"):dman.find(".SH", dman.find(".SH FORMATS") + 1)]
    for name in implemented(t):
        for what, text in (("NAME", name_line), ("DESCRIPTION", desc)):
            check(re.search(r"\b%s\b" % name.upper(), text),
                  "kimodo-exportd.8 %s does not name the format %s: %r", what, name, text)
        check("\\fB%s\\fR" % name in fmts, "kimodo-exportd.8 FORMATS lacks %s", name)


@R.test
def test_bash_completion():
    """the completion offers every format and every choice, and no file names after a
    flag that takes a number"""
    t = tables()
    comp = read("packaging/completion/kimodo-export")
    cases = {}
    for m in re.finditer(r"^\s*([-\w |]+)\)\s*(.*?);;", comp, re.M):
        for fl in m.group(1).split("|"):
            cases[fl.strip()] = m.group(2)

    def words(fl):
        check(fl in cases, "completion: no case for %s", fl)
        m = re.search(r"compgen -W '([^']*)'", cases[fl])
        return m.group(1).split() if m else None

    for fl in ("--formats", "--to"):
        offered = set(w for w in words(fl) if "," not in w)
        check_equal(offered, set(implemented(t)), "completion of %s" % fl)
    for o in t["format_options"]:
        if o["type"] == "choice":
            check_equal(words(flag(o["name"])), o["choices"], "completion of %s" % flag(o["name"]))
        elif o["type"] == "numbers":
            check_equal(words(flag(o["name"])), None, "completion after %s" % flag(o["name"]))
    for o in t["request_options"]:
        if o["type"] == "number":
            check_equal(words(flag(o["name"])), None, "completion after %s" % flag(o["name"]))


@R.test
def test_python_client():
    """the Python client's options are the tables' options, with their types"""
    t = tables()
    sys.path.insert(0, os.path.join(SOURCE, "client", "python", "src"))
    try:
        from kimodo_export import request
    finally:
        sys.path.pop(0)
    import inspect
    named = inspect.signature(request.export_header).parameters
    types = {"bool": "bool", "choice": "choice", "numbers": "numbers", "number": "number"}
    rows = {o["name"]: o for o in t["format_options"] + t["request_options"]}
    for name, o in rows.items():
        if name in named:  # a named argument of export(): its default is the table's
            d = named[name].default
            check(d == o["default"] and type(d) in (bool, int, float),
                  "Python export_header(%s=%r), the table's default is %r", name, d,
                  o["default"])
            continue
        check(name in request.OPTION_TYPES, "Python client: option %s missing from OPTIONS",
              name)
        check_equal(request.OPTION_TYPES[name], types[o["type"]], "Python type of %s" % name)
    for name, (lo, hi) in request.RATE_RANGES.items():
        check_equal((lo, hi), (rows[name]["min"], rows[name]["max"]), "Python range of %s" % name)
    for o in t["request_options"]:
        if o["type"] == "number":
            check(o["name"] in request.RATE_RANGES, "Python client: no range for %s", o["name"])
    for name in request.OPTION_TYPES:
        check(name in rows, "Python client: OPTIONS has %s, which no table has", name)
    check_equal(request.OPTIONS, tuple(request.OPTION_TYPES), "OPTIONS")


def protocol_rows():
    """PROTOCOL.md 4.2's table: key -> (type, default, rule)."""
    doc = read("proto/PROTOCOL.md")
    sec = doc[doc.find("### 4.2 export"):doc.find("### 4.3")]
    rows = {}
    for line in sec.splitlines():
        m = re.match(r"\|\s*`(\w+)`\s*\|([^|]*)\|([^|]*)\|(.*)\|\s*$", line)
        if m:
            rows[m.group(1)] = tuple(c.strip() for c in m.groups()[1:])
    twice = doc[doc.find("A key the protocol defines"):]
    twice = twice[:twice.find("given twice")]
    return rows, twice


@R.test
def test_protocol_table():
    """PROTOCOL.md's request table has one row per option of the two tables, with the
    table's type, default and range, and no row for an option the tables lack"""
    t = tables()
    rows, twice = protocol_rows()
    want_type = {"bool": "bool", "number": "number", "choice": "string",
                 "numbers": "array of numbers"}
    for o in t["request_options"] + t["format_options"]:
        name = o["name"]
        check(name in rows, "PROTOCOL.md 4.2 has no row for %s", name)
        typ, dflt, rule = rows[name]
        check_equal(typ, want_type[o["type"]], "PROTOCOL.md type of %s" % name)
        d = o["default"]
        if isinstance(d, bool):
            want = "true" if d else "false"
        elif isinstance(d, str):
            want = '`"%s"`' % d
        elif d is None:
            want = None  # no default: "—" or a phrase ("skeleton's 16")
        else:
            want = "%g" % d
        if want is not None:
            check_equal(dflt, want, "PROTOCOL.md default of %s" % name)
        elif o["type"] == "number":
            check_equal(dflt, "—", "PROTOCOL.md default of %s" % name)
        if o["type"] == "number":
            rng = "≥ %g and ≤ %g" % (o["min"], o["max"])
            check(rng in rule, "PROTOCOL.md %s: the rule %r lacks the range %r", name, rule, rng)
        for c in o.get("choices") or []:
            check('"%s"' % c in rule, "PROTOCOL.md %s: choice %s not in %r", name, c, rule)
        check("`%s`," % name in twice, "PROTOCOL.md: %s missing from the no-key-twice list",
              name)
    known = set(o["name"] for o in t["request_options"] + t["format_options"])
    for key in rows:
        check(key in known or key in fixed_keys_help(),
              "PROTOCOL.md 4.2 has a row for %s, which neither table has", key)
    log("PROTOCOL.md 4.2: %d rows, %d of them the tables' options" % (len(rows), len(known)))


@R.test
def test_deb_description():
    """the .deb's summary and description name every format"""
    t = tables()
    cm = read("CMakeLists.txt")
    for var in ("CPACK_PACKAGE_DESCRIPTION_SUMMARY", "CPACK_PACKAGE_DESCRIPTION"):
        m = re.search(r"set\(%s\s+\"((?:[^\"\\]|\\.)*)\"\)" % var, cm, re.S)
        check(m is not None, "CMakeLists.txt: no %s", var)
        for name in implemented(t):
            check(re.search(r"\b%s\b" % name.upper(), m.group(1)),
                  "CMakeLists.txt %s does not name the format %s: %r", var, name, m.group(1))


if __name__ == "__main__":
    raise SystemExit(R.run())

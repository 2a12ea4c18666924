"""Installing and packaging this build: `cmake --install` into a staging prefix puts every file
in place (and nothing else); a C program built with `pkg-config --cflags --libs kimodo-export`
against the staged library (shared, then static) pushes a motion to a live daemon; `cpack -G
DEB` builds a .deb whose contents, dependencies, conffile and maintainer scripts are checked.
The build folder is the parent of $KX_BIN (or $KX_BUILD)."""
import os
import re
import shutil
import stat
import subprocess
import sys
import tempfile

import numpy as np

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_install")
BUILD = os.environ.get("KX_BUILD") or os.path.dirname(kxtest.BIN)
VERSION = "0.1.0"


def cache(key):
    with open(os.path.join(BUILD, "CMakeCache.txt")) as f:
        for line in f:
            k, _, v = line.strip().partition("=")
            if k.split(":")[0] == key:
                return v
    return None


LIBDIR = cache("CMAKE_INSTALL_LIBDIR") or "lib"
SANITIZED = cache("KX_SANITIZE") == "ON"

EXPECTED = [
    "bin/kimodo-exportd", "bin/kimodo-export",
    LIBDIR + "/libkimodo-export.so", LIBDIR + "/libkimodo-export.so.0",
    LIBDIR + "/libkimodo-export.so." + VERSION, LIBDIR + "/libkimodo-export.a",
    LIBDIR + "/kimodo-export/kimodo-export-s3.so", LIBDIR + "/kimodo-export/kimodo-export-tls.so",
    LIBDIR + "/pkgconfig/kimodo-export.pc",
    "include/kimodo-export/kxclient.h", "include/kimodo-export/common/kx_error.h",
    "include/kimodo-export/common/kx_dtype.h",
    "lib/systemd/system/kimodo-exportd.service", "lib/systemd/system/kimodo-exportd.socket",
    "lib/sysusers.d/kimodo-exportd.conf",
    "etc/kimodo-exportd.conf", "share/kimodo-exportd/kimodo-exportd.conf",
    "share/man/man8/kimodo-exportd.8", "share/man/man1/kimodo-export.1",
    "share/bash-completion/completions/kimodo-export",
    "share/bash-completion/completions/kimodo-exportd",
]


def tmpdir():
    base = tempfile.gettempdir()
    return tempfile.mkdtemp(prefix="kx-in-", dir=base if len(base) < 64 else "/tmp")


def sh(argv, env=None, cwd=None, timeout=300):
    p = subprocess.run(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, cwd=cwd,
                       timeout=timeout)
    return p.returncode, p.stdout.decode("utf-8", "replace")


def files_below(top):
    out = set()
    for dirpath, _, filenames in os.walk(top):
        for f in filenames:
            out.add(os.path.relpath(os.path.join(dirpath, f), top))
    return out


_STAGE = []


def stage():
    """This build installed into a staging prefix (once per run)."""
    if not _STAGE:
        prefix = os.path.join(tmpdir(), "stage")
        rc, out = sh(["cmake", "--install", BUILD, "--prefix", prefix])
        check(rc == 0, "cmake --install failed:\n%s", out)
        _STAGE.append(prefix)
    return _STAGE[0]


@R.test
def test_install_tree():
    """cmake --install --prefix STAGE installs exactly the expected files; the programs run
    from there; the shared library exports just the functions of its headers; the units and
    the .pc name the staged paths; the man page covers every setting of --help"""
    prefix = stage()
    got = files_below(prefix)
    for f in sorted(got):
        st = os.lstat(os.path.join(prefix, f))
        log("%s %s" % (stat.filemode(st.st_mode), f))
    missing = sorted(set(EXPECTED) - got)
    extra = sorted(got - set(EXPECTED))
    check(not missing, "not installed: %s", missing)
    check(not extra, "installed but not expected: %s", extra)
    for exe in ("bin/kimodo-exportd", "bin/kimodo-export"):
        check(os.access(os.path.join(prefix, exe), os.X_OK), "%s is not executable", exe)
    rc, out = sh([os.path.join(prefix, "bin", "kimodo-exportd"), "--version"])
    log("staged kimodo-exportd --version -> %d %s" % (rc, out.strip()))
    check(rc == 0 and VERSION in out, "staged daemon --version: %d %r", rc, out)
    rc, out = sh([os.path.join(prefix, "bin", "kimodo-export"), "--help"])
    check_equal(rc, 0, "staged kimodo-export --help exit status")
    s3_module_staged(prefix)
    tls_module_staged(prefix)
    with open(os.path.join(prefix, "lib/systemd/system/kimodo-exportd.service")) as f:
        unit = f.read()
    want = "ExecStart=%s/bin/kimodo-exportd --config %s/etc/kimodo-exportd.conf" % (prefix, prefix)
    check(want in unit, "the service lacks %r", want)
    # the shared library exports exactly the functions its installed headers declare
    incdir = os.path.join(prefix, "include", "kimodo-export")
    declared = set()
    for h in [os.path.join(dp, f) for dp, _, fs in os.walk(incdir) for f in fs]:
        with open(h) as f:
            code = re.sub(r"/\*.*?\*/", "", f.read(), flags=re.S)
        declared |= set(re.findall(r"\b(kx_\w+)\s*\(", code))
    rc, out = sh(["nm", "-D", "--defined-only", os.path.join(prefix, LIBDIR, "libkimodo-export.so")])
    check_equal(rc, 0, "nm -D exit status")
    exported = {l.split()[2] for l in out.splitlines()
                if len(l.split()) == 3 and l.split()[1] in "TW"}
    log("libkimodo-export.so exports %d functions, the headers declare %d"
        % (len(exported), len(declared)))
    check(len(declared) >= 20, "found only %d declarations: %s", len(declared), sorted(declared))
    check(not exported - declared, "exported but not in the headers: %s",
          sorted(exported - declared))
    check(not declared - exported, "declared but not exported: %s", sorted(declared - exported))
    with open(os.path.join(prefix, LIBDIR, "pkgconfig/kimodo-export.pc")) as f:
        pc = f.read()
    check("prefix=%s\n" % prefix in pc, "the .pc does not name the stage:\n%s", pc)
    log("service: " + want)
    # the man page: written from --man, so every setting of --help is in it
    with open(os.path.join(prefix, "share/man/man8/kimodo-exportd.8")) as f:
        man = f.read()
    rc, helptext = sh([kxtest.DAEMON, "--help"])
    flags = set(re.findall(r"^       (--[a-z-]+)", helptext, re.M))
    absent = sorted(fl for fl in flags if fl.replace("-", "\\-") not in man)
    check(len(flags) >= 20 and not absent, "flags of --help missing from the man page: %s", absent)
    check(man.startswith(".TH KIMODO-EXPORTD 8"), "man page header: %r", man[:40])
    if shutil.which("groff"):
        rc, out = sh(["groff", "-man", "-Tutf8", "-ww", "-z",
                      os.path.join(prefix, "share/man/man8/kimodo-exportd.8")])
        log("groff -man -ww -z -> exit %d %s" % (rc, out.strip()))
        check(rc == 0 and out.strip() == "", "groff warnings: %s", out)
    log("man page: %d flags of --help all present" % len(flags))


def needed(path):
    rc, out = sh(["readelf", "-d", path])
    check_equal(rc, 0, "readelf -d %s exit status" % path)
    return re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", out)


def s3_module_staged(prefix):
    """kimodo-export starts without libcurl and libxml2; the staged S3 module has them and
    is found from the staged program (an s3:// input gets as far as the network)"""
    exe = os.path.join(prefix, "bin", "kimodo-export")
    libs = needed(exe)
    log("kimodo-export needs %s" % " ".join(libs))
    check(libs and not [l for l in libs if l.startswith(("libcurl", "libxml2"))],
          "kimodo-export links the S3 libraries: %s", libs)
    mod = needed(os.path.join(prefix, LIBDIR, "kimodo-export", "kimodo-export-s3.so"))
    check([l for l in mod if l.startswith("libcurl")] and
          [l for l in mod if l.startswith("libxml2")], "the S3 module's libraries: %s", mod)
    env = dict(os.environ, AWS_ACCESS_KEY_ID="k", AWS_SECRET_ACCESS_KEY="s")
    out_dir = os.path.join(tmpdir(), "out")
    rc, out = sh([exe, "convert", "--s3-endpoint", "http://127.0.0.1:1", "-o", out_dir,
                  "s3://bucket/clips/"], env=env)
    log("staged convert s3:// with no server -> %d %s" % (rc, out.strip()))
    check(rc != 0 and "S3: GET s3://bucket/" in out and "module" not in out,
          "the staged S3 module: %d %s", rc, out)
    check(not os.path.exists(out_dir) or not os.listdir(out_dir), "files written: %s", out_dir)
    # the program alone, without the module: local files convert, s3:// names the module
    alone = os.path.join(tmpdir(), "bin")
    os.makedirs(alone)
    shutil.copy(exe, alone)
    exe = os.path.join(alone, "kimodo-export")
    rc, out = sh([exe, "convert", "--s3-endpoint", "http://127.0.0.1:1", "-o", out_dir,
                  "s3://bucket/clips/"], env=env)
    log("convert s3:// without the module -> %d %s" % (rc, out.strip()))
    check(rc != 0 and "S3 module" in out and "kimodo-export-s3.so" in out,
          "without the S3 module: %d %s", rc, out)
    check(not os.path.exists(out_dir) or not os.listdir(out_dir), "files written: %s", out_dir)
    src = os.path.join(kxtest.DATA, "examples", "g1-01_single_text_prompt", "motion.npz")
    rc, out = sh([exe, "convert", "--to", "csv", "-o", out_dir, src])
    check(rc == 0 and os.listdir(out_dir), "a local convert without the S3 module: %d %s", rc, out)
    log("a local convert without the module -> %d, wrote %s" % (rc, os.listdir(out_dir)))


def tls_module_staged(prefix):
    """kimodo-export starts without OpenSSL; the staged TLS module has it and is found from
    the staged program (a tls: address gets as far as the network); a copy of the program
    without the module names it"""
    exe = os.path.join(prefix, "bin", "kimodo-export")
    libs = needed(exe)
    check(not [l for l in libs if l.startswith(("libssl", "libcrypto"))],
          "kimodo-export links OpenSSL: %s", libs)
    mod = needed(os.path.join(prefix, LIBDIR, "kimodo-export", "kimodo-export-tls.so"))
    check([l for l in mod if l.startswith("libssl")], "the TLS module's libraries: %s", mod)
    rc, out = sh([exe, "ping", "--tcp", "tls:127.0.0.1:1", "--timeout", "5"])
    log("staged ping tls:127.0.0.1:1 -> %d %s" % (rc, out.strip()))
    check(rc == 1 and "connection refused" in out and "module" not in out,
          "the staged TLS module: %d %s", rc, out)
    alone = os.path.join(tmpdir(), "bin")
    os.makedirs(alone)
    shutil.copy(exe, alone)
    rc, out = sh([os.path.join(alone, "kimodo-export"), "ping", "--tcp", "tls:127.0.0.1:1"])
    log("ping tls: without the module -> %d %s" % (rc, out.strip()))
    check(rc == 1 and "TLS module" in out and "kimodo-export-tls.so" in out,
          "without the TLS module: %d %s", rc, out)
    rc, out = sh([os.path.join(alone, "kimodo-export"), "ping", "--tcp", "127.0.0.1:1"])
    check(rc == 1 and "connection refused" in out, "plain TCP without the TLS module: %d %s",
          rc, out)


PROGRAM = r"""
/* Pushes one smplx22 motion (identity rotations) to the daemon at argv[1] as argv[2]. */
#include <kxclient.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#ifdef cJSON__h
#error "kxclient.h pulled in cJSON's header"
#endif

enum { T = 5, J = 22 };
static float rot[T][J][3][3];

int main(int argc, char **argv) {
  if (argc != 3)
    return 64;
  for (int t = 0; t < T; t++)
    for (int j = 0; j < J; j++)
      for (int k = 0; k < 3; k++)
        rot[t][j][k][k] = 1.0f;
  kx_error err;
  kx_client *c;
  if (kx_client_connect_unix(argv[1], 30000, &c, &err) < 0) {
    fprintf(stderr, "connect: %s\n", err.message);
    return 1;
  }
  char version[64];
  if (kx_client_ping(c, version, sizeof version, &err) < 0) {
    fprintf(stderr, "ping: %s\n", err.message);
    return 1;
  }
  kx_client_array a = {.name = "global_rot_mats", .dtype = "<f4", .ndim = 4,
                       .shape = {T, J, 3, 3}, .data = rot};
  const char *formats[] = {"npz"};
  kx_export_opts o = {.skeleton = "smplx22", .output = argv[2], .formats = formats,
                      .n_formats = 1, .extra_json = "{\"id\": \"from-extra\"}"};
  kx_reply r;
  if (kx_client_export(c, &a, 1, &o, &r, &err) < 0) {
    fprintf(stderr, "export: %s\n", err.message);
    return 1;
  }
  int rc = r.ok ? 0 : 2;
  if (!r.ok)
    fprintf(stderr, "export refused: %s: %s\n", r.code_name, r.message);
  /* the reply as text, and through the accessors */
  const char *id = kx_reply_string(&r, "id");
  double frames = 0;
  if (id == NULL || strcmp(id, "from-extra") != 0 || strstr(r.json, "\"from-extra\"") == NULL ||
      kx_reply_number(&r, "frames", &frames) < 0 || frames != T) {
    fprintf(stderr, "reply: id %s, frames %g: %s\n", id ? id : "(none)", frames, r.json);
    rc = 3;
  }
  char *stats;
  if (kx_client_stats(c, &stats, &err) < 0) {
    fprintf(stderr, "stats: %s\n", err.message);
    return 1;
  }
  free(stats);
  for (int i = 0; i < r.n_paths; i++)
    printf("%s %s\n", version, r.paths[i]);
  kx_reply_free(&r);
  kx_client_close(c);
  return rc;
}
"""


@R.test
def test_pkg_config_program():
    """a C program compiled with pkg-config --cflags --libs kimodo-export (PKG_CONFIG_PATH to
    the stage) runs on the staged shared library and pushes a motion (extra_json, the reply's
    text and accessors, stats); linked with the staged static library and pkg-config --static
    it needs no libkimodo-export.so; neither the headers nor the flags of a shared link bring
    in cJSON"""
    prefix = stage()
    tmp = tmpdir()
    src = os.path.join(tmp, "push.c")
    with open(src, "w") as f:
        f.write(PROGRAM)
    env = dict(os.environ, PKG_CONFIG_PATH=os.path.join(prefix, LIBDIR, "pkgconfig"))
    rc, cflags = sh(["pkg-config", "--cflags", "kimodo-export"], env=env)
    check(rc == 0, "pkg-config --cflags: %s", cflags)
    rc, libs = sh(["pkg-config", "--libs", "kimodo-export"], env=env)
    check(rc == 0, "pkg-config --libs: %s", libs)
    rc, slibs = sh(["pkg-config", "--static", "--libs", "kimodo-export"], env=env)
    check(rc == 0, "pkg-config --static --libs: %s", slibs)
    log("pkg-config --cflags: %s" % cflags.strip())
    log("pkg-config --libs: %s" % libs.strip())
    log("pkg-config --static --libs: %s" % slibs.strip())
    check("-I%s/include/kimodo-export" % prefix in cflags, "cflags do not name the stage")
    # users compile against the client API alone: nothing of cJSON in the flags for a shared
    # link, and the staged headers include only each other and the C library
    check("cjson" not in (cflags + libs).lower(), "cJSON in the flags: %s %s", cflags, libs)
    check("-lcjson" in slibs.split(), "the static link lacks -lcjson: %s", slibs)
    incdir = os.path.join(prefix, "include", "kimodo-export")
    staged = sorted(os.path.relpath(os.path.join(dp, f), incdir)
                    for dp, _, fs in os.walk(incdir) for f in fs)
    for h in staged:
        with open(os.path.join(incdir, h)) as f:
            incs = re.findall(r'^\s*#\s*include\s*([<"])([^>"]+)[>"]', f.read(), re.M)
        log("%s includes %s" % (h, ", ".join(n for _, n in incs)))
        for kind, name in incs:
            # a quoted name is found beside the header, or under the -I folder
            ok = (any(os.path.exists(os.path.join(d, name))
                      for d in (os.path.dirname(os.path.join(incdir, h)), incdir))
                  if kind == '"' else name in ("stddef.h", "stdint.h", "stdbool.h"))
            check(ok, "staged %s includes %s%s, which a user may not have", h, kind, name)
    cc = cache("CMAKE_C_COMPILER") or "cc"
    extra = ["-fsanitize=address,undefined"] if SANITIZED else []  # the library is built so
    static_lib = os.path.join(prefix, LIBDIR, "libkimodo-export.a")
    builds = {
        "shared": [cc, "-std=c11", "-Wall", "-Wextra", "-Werror", src, "-o",
                   os.path.join(tmp, "push-shared")] + extra + cflags.split() + libs.split(),
        "static": [cc, "-std=c11", "-Wall", "-Wextra", "-Werror", src, "-o",
                   os.path.join(tmp, "push-static")] + extra + cflags.split() +
                  [static_lib if w == "-lkimodo-export" else w for w in slibs.split()],
    }
    run_env = dict(os.environ, LD_LIBRARY_PATH=os.path.join(prefix, LIBDIR))
    d = kxtest.Daemon()
    with d:
        for kind, argv in builds.items():
            rc, out = sh(argv)
            log("$ %s -> %d %s" % (" ".join(os.path.basename(a) if a == src else a
                                           for a in argv), rc, out.strip()))
            check(rc == 0, "compiling the %s program failed:\n%s", kind, out)
            exe = argv[argv.index("-o") + 1]
            rc, ldd = sh(["ldd", exe], env=run_env)
            linked = [l.strip() for l in ldd.splitlines() if "libkimodo-export" in l]
            log("ldd %s: %s" % (os.path.basename(exe), linked or "no libkimodo-export"))
            if kind == "shared":
                check(linked and os.path.join(prefix, LIBDIR) in linked[0],
                      "the shared program does not load the staged library: %s", ldd)
            else:
                check(not linked, "the static program loads libkimodo-export: %s", ldd)
            stem = "pc/%s" % kind
            rc, out = sh([exe, d.sock_path, stem], env=run_env if kind == "shared" else None)
            log("%s %s %s -> %d %s" % (os.path.basename(exe), d.sock_path, stem, rc, out.strip()))
            check_equal(rc, 0, "exit status of the %s program" % kind)
            check_equal(out.split(), [VERSION, stem + ".npz"], "what the %s program printed" % kind)
            with np.load(d.path(stem + ".npz"), allow_pickle=False) as z:
                g = z["global_rot_mats"]
            check_equal(g.shape, (5, 22, 3, 3), "global_rot_mats shape written")
            check(np.allclose(g, np.eye(3)), "the rotations written are not the identities sent")
    shutil.rmtree(tmp, ignore_errors=True)


@R.test
def test_deb():
    """cpack -G DEB builds kimodo-exportd_<version>-1_<arch>.deb: dpkg -c lists the files under
    /usr and /etc, dpkg-deb -I shows the libraries as dependencies, the units inside name
    /usr/bin and /etc, /etc/kimodo-exportd.conf is a conffile and the maintainer scripts are
    executable shell that parses"""
    tmp = tmpdir()
    rc, out = sh(["cpack", "-G", "DEB", "--config", os.path.join(BUILD, "CPackConfig.cmake"),
                  "-B", tmp], cwd=BUILD, timeout=600)
    log("cpack -G DEB -> %d: %s" % (rc, " | ".join(out.strip().splitlines()[-2:])))
    check(rc == 0, "cpack failed:\n%s", out)
    debs = [f for f in os.listdir(tmp) if f.endswith(".deb")]
    check(len(debs) == 1 and re.match(r"kimodo-exportd_%s-1_[a-z0-9]+\.deb$" % re.escape(VERSION),
                                      debs[0]), "package files: %s", debs)
    deb = os.path.join(tmp, debs[0])
    rc, listing = sh(["dpkg", "-c", deb])
    check_equal(rc, 0, "dpkg -c exit status")
    log("dpkg -c %s:\n      %s" % (debs[0], listing.strip().replace("\n", "\n      ")))
    paths = {l.split()[5].lstrip(".") for l in listing.splitlines() if len(l.split()) >= 6}
    want = {("/" + f if f.startswith("etc/") else "/usr/" + f) for f in EXPECTED}
    missing = sorted(want - paths)
    check(not missing, "not in the package: %s", missing)
    rc, info = sh(["dpkg-deb", "-I", deb])
    check_equal(rc, 0, "dpkg-deb -I exit status")
    fields = dict(re.findall(r"^ ([A-Za-z-]+): (.*)$", info, re.M))
    log("Package: %s, Version: %s" % (fields.get("Package"), fields.get("Version")))
    log("Depends: %s" % fields.get("Depends"))
    check_equal(fields.get("Package"), "kimodo-exportd", "Package")
    deps = {d.strip().split()[0] for d in fields.get("Depends", "").split(",") if d.strip()}
    for lib in ("libuv1", "libcjson1", "zlib1g", "libsystemd0"):
        check(lib in deps, "Depends lacks %s: %s", lib, fields.get("Depends"))
    x = os.path.join(tmp, "x")
    rc, out = sh(["dpkg-deb", "-R", deb, x])
    check_equal(rc, 0, "dpkg-deb -R exit status (%s)" % out)
    with open(os.path.join(x, "usr/lib/systemd/system/kimodo-exportd.service")) as f:
        unit = f.read()
    want_exec = "ExecStart=/usr/bin/kimodo-exportd --config /etc/kimodo-exportd.conf"
    check(want_exec in unit, "the packaged service lacks %r", want_exec)
    with open(os.path.join(x, "usr", LIBDIR, "pkgconfig/kimodo-export.pc")) as f:
        check("prefix=/usr\n" in f.read(), "the packaged .pc does not say prefix=/usr")
    with open(os.path.join(x, "DEBIAN/conffiles")) as f:
        check_equal(f.read().split(), ["/etc/kimodo-exportd.conf"], "conffiles")
    for script in ("postinst", "prerm", "postrm"):
        p = os.path.join(x, "DEBIAN", script)
        check(os.access(p, os.X_OK), "%s is not executable", script)
        rc, out = sh(["sh", "-n", p])
        check(rc == 0, "%s does not parse: %s", script, out)
    log("packaged service: %s; conffiles and maintainer scripts fine" % want_exec)
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    try:
        sys.exit(R.run())
    finally:
        for s in _STAGE:
            shutil.rmtree(os.path.dirname(s), ignore_errors=True)

"""Out of space leaves nothing partial, on one daemon each:

(a) RLIMIT_FSIZE, set on the running daemon with prlimit (it ignores SIGXFSZ, so a write
    past the limit fails with EFBIG): a file larger than the limit, a request whose first
    file fits and whose second does not, a batch in a new folder, an overwrite of a small
    file by a large one, and a long UTF-8 path. Each fails with io_error whose message names
    the file's path relative to the root (never the root's absolute path) and the reason;
    the root is unchanged (no temporary, no new file or folder, the old file of the overwrite
    intact) and a small request still succeeds. Then the limit is raised and the same
    requests succeed on the same daemon, with valid files.
(b) A real ENOSPC on a 2 MiB tmpfs mounted as the output root: the file system is filled,
    the requests fail the same way, the filler is removed, and they succeed.
(c) The same with a tmpfs out of inodes: making a folder or a temporary fails (with none
    free, and with one free, so that the first step succeeds and must be undone).

(b) and (c) need no privilege: each runs this file again (--only TEST) inside a user+mount
namespace of its own (`unshare --user --map-root-user --mount`), where it may mount a tmpfs
and starts its daemon; the namespace's mounts are private and vanish with it. Without user
namespaces, root mounts the tmpfs directly; otherwise the test skips, saying why (a failure
under CI=true)."""
import errno
import os
import resource
import subprocess
import sys

import numpy as np

import kxtest
from kxtest import check, check_equal, log

R = kxtest.Runner("test_disk_full")

LIMIT = 32 << 10  # RLIMIT_FSIZE for (a)
LEAVE = 48 << 10  # bytes left free on the tmpfs for (b)
T = 30
SOMA = kxtest.clip(kxtest.load_example("soma-01_single_text_prompt"), T)  # NPZ ~190 KiB
SMALL = kxtest.clip(SOMA, 2)                                              # NPZ ~14 KiB
# identity rotations: the deflated NPZ is a few KiB, the BVH ~75 KiB
IDENT = {"global_rot_mats": np.tile(np.eye(3, dtype="<f4"), (T, 30, 1, 1))}
LONG_STEM = "full/" + "\u20ac" * 80 + "/" + "\u20ac" * 80  # 486 bytes of UTF-8


def requests(tag):
    """(what, arrays, fields, the file the error must name or a tuple of files it may name)
    of the requests that cannot fit, in the order they are sent; the overwrite one needs
    overwrite_target() first."""
    s = "full/" + tag
    return [
        ("one NPZ of ~190 KiB", SOMA, dict(output=s + "/big", formats=["npz"]),
         s + "/big.npz"),
        # the two files are written at once when a worker is idle: the disk may run out
        # under either, and the message names the one that hit it first
        ("NPZ fits (deflated, a few KiB), the BVH beside it (~75 KiB) does not", IDENT,
         dict(output=s + "/two", formats=["npz", "bvh"], compress=True),
         (s + "/two.bvh", s + "/two.npz")),
        ("2 samples into a new folder", {k: np.stack([v, v]) for k, v in SOMA.items()},
         dict(output=s + "/batch/b", formats=["npz"]), s + "/batch/b/b_00.npz"),
        ("overwrite of a small file by a large one", SOMA,
         dict(output=s + "/old", formats=["npz"], overwrite=True), s + "/old.npz"),
        ("a long UTF-8 path", SOMA, dict(output=LONG_STEM + tag, formats=["npz"]), None),
    ]


def export(d, arrays, **fields):
    fields.setdefault("skeleton", "somaskel30")
    with d.connect(timeout=120) as c:
        return c.export(arrays, **fields)


def overwrite_target(d, tag):
    """A small file that the overwrite request must leave intact; returns its content."""
    r = export(d, SMALL, output="full/%s/old" % tag, formats=["npz"])
    check(r.get("ok") is True, "the small export failed: %s", r)
    with open(d.path("full/%s/old.npz" % tag), "rb") as f:
        return f.read()


def expect_failures(d, tag, reason, old):
    """Every request of requests(tag) fails with io_error naming its file and `reason`, and
    changes nothing in the root (old: the overwrite target's content). Returns the number
    of cases."""
    n = 0
    for what, arrays, fields, target in requests(tag):
        before = kxtest.snapshot(d.root)
        r = export(d, arrays, **fields)
        code, msg = kxtest.reply_error(r)
        log("%s -> %s" % (what, r.get("error", r)))
        check_equal(code, "io_error", what + ": code")
        named = target if target is not None else "full/\u20ac\u20ac"
        names = named if isinstance(named, tuple) else (named,)
        check(any(n in msg for n in names), "%s: message %r does not name %s", what, msg,
              " or ".join(names))
        check(reason in msg, "%s: message %r does not give the reason %r", what, msg, reason)
        check(d.root not in msg and d.tmp not in msg, "%s: message %r shows the absolute root",
              what, msg)
        diff = kxtest.tree_diff(before, kxtest.snapshot(d.root))
        check(not diff, "%s: the root changed: %s", what, diff)
        tmps = kxtest.temporaries(d.root)
        check(not tmps, "%s: temporaries left: %s", what, tmps)
        n += 1
    with open(d.path("full/%s/old.npz" % tag), "rb") as f:
        check(f.read() == old, "the overwritten file changed although the request failed")
    log("the old file of the overwrite is intact (%d bytes)" % len(old))
    check(d.ping().get("ok") is True, "ping after the failures")
    r = export(d, SMALL, output="full/%s/small" % tag, formats=["npz"])
    log("a small request meanwhile: %s" % (r.get("paths") or r))
    check(r.get("ok") is True, "a small request failed while space was short: %s", r)
    return n


def expect_success(d, tag):
    """The same requests now succeed and write valid files."""
    for what, arrays, fields, target in requests(tag):
        r = export(d, arrays, **fields)
        log("%s -> %s" % (what, r.get("paths") or r))
        check(r.get("ok") is True, "%s failed once space was back: %s", what, r)
        for p in r["paths"]:
            full = d.path(p)
            bad = (kxtest.validate_bvh(full, frames=T) if p.endswith(".bvh")
                   else kxtest.validate_npz(full))
            check(not bad, "%s: %s", p, bad)
    tmps = kxtest.temporaries(d.root)
    check(not tmps, "temporaries left: %s", tmps)


@R.test
def test_rlimit_fsize():
    """(a) RLIMIT_FSIZE on the daemon: io_error naming the path, nothing partial, then ok"""
    d = kxtest.Daemon().start()
    try:
        pid = d.proc.pid
        old = overwrite_target(d, "rlimit")
        resource.prlimit(pid, resource.RLIMIT_FSIZE, (LIMIT, resource.RLIM_INFINITY))
        log("RLIMIT_FSIZE of pid %d set to %d bytes: %s"
            % (pid, LIMIT, resource.prlimit(pid, resource.RLIMIT_FSIZE)))
        n = expect_failures(d, "rlimit", "too large", old)
        resource.prlimit(pid, resource.RLIMIT_FSIZE,
                         (resource.RLIM_INFINITY, resource.RLIM_INFINITY))
        log("limit raised: %s; the same %d requests again" % (
            resource.prlimit(pid, resource.RLIMIT_FSIZE), n))
        expect_success(d, "rlimit")
    except BaseException:
        d.kill()
        raise
    d.stop()


IN_NS = "KX_DISK_FULL_IN_NS"  # set in the copy of this file run inside the namespace
UNSHARE = ["unshare", "--user", "--map-root-user", "--mount"]


def userns_why_not():
    """None when unshare can make a user+mount namespace here, else why not."""
    try:
        p = subprocess.run(UNSHARE + ["true"], stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as e:
        return "unshare could not run: %s" % e
    if p.returncode != 0:
        return "unshare failed (exit %d): %s" % (p.returncode,
                                                 p.stdout.decode(errors="replace").strip())
    return None


def in_namespace(fn):
    """Runs test fn in a fresh user+mount namespace when this process is not in one already;
    returns False when the caller should run it here (inside the namespace, or as root without
    user namespaces)."""
    if os.environ.get(IN_NS) == "1":
        return False
    why = userns_why_not()
    if why is not None:
        if os.geteuid() == 0:
            log("no user namespace (%s): mounting as root" % why)
            return False
        kxtest.skip("no tmpfs: no user namespace (%s) and not root (euid %d)"
                    % (why, os.geteuid()))
    argv = UNSHARE + ["--", sys.executable, os.path.abspath(__file__), "--only", fn.__name__]
    log("$ " + " ".join(argv))
    env = dict(os.environ, **{IN_NS: "1"})
    p = subprocess.run(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env,
                       timeout=600)
    for line in p.stdout.decode(errors="replace").splitlines():
        log("ns| " + line)
    if p.returncode == kxtest.SKIP_EXIT:
        kxtest.skip("inside the namespace: %s" % fn.__name__)
    check(p.returncode == 0, "%s inside the namespace exited %d", fn.__name__, p.returncode)
    return True


def mount_tmpfs(path, extra=None):
    """Mounts a 2 MiB tmpfs on path; returns None or why it could not."""
    opts = "size=2m,mode=0755" + ("," + extra if extra else "")
    try:
        p = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", path],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as e:
        return "mount could not run: %s" % e
    if p.returncode != 0:
        return "mount -t tmpfs failed (exit %d): %s" % (p.returncode,
                                                        p.stdout.decode(errors="replace").strip())
    return None


def fill(path, leave):
    """Fills the file system holding path up to ENOSPC, then frees `leave` bytes."""
    filler = os.path.join(path, "filler")
    chunk = b"\xa5" * (64 << 10)
    with open(filler, "wb") as f:
        try:
            while True:
                f.write(chunk)
                f.flush()
        except OSError as e:
            check(e.errno == errno.ENOSPC, "filling stopped with %s", e)
    size = os.path.getsize(filler)
    os.truncate(filler, max(0, size - leave))
    st = os.statvfs(path)
    log("filled: filler %d bytes, %d bytes free" % (os.path.getsize(filler),
                                                    st.f_bavail * st.f_frsize))
    return filler


@R.test
def test_tmpfs_enospc():
    """(b) a full 2 MiB tmpfs as the root: io_error naming the path, nothing partial, then ok"""
    if in_namespace(test_tmpfs_enospc):
        return
    d = kxtest.Daemon()
    os.makedirs(d.root)
    why = mount_tmpfs(d.root)
    if why is not None:
        d.cleanup()
        kxtest.skip("no tmpfs for a real ENOSPC: %s" % why)
    try:
        log("tmpfs of 2 MiB mounted on %s" % d.root)
        d.start()
        old = overwrite_target(d, "enospc")
        # room for the small files (a small request, the deflated NPZ), not more
        filler = fill(d.root, LEAVE)
        expect_failures(d, "enospc", "No space left", old)
        os.remove(filler)
        st = os.statvfs(d.root)
        log("filler removed: %d bytes free" % (st.f_bavail * st.f_frsize))
        expect_success(d, "enospc")
        d.stop()
    except BaseException:
        d.kill()
        raise
    finally:
        unmount(d)


def unmount(d):
    """Unmounts the tmpfs on d.root (lazily if busy) and removes the test's folder."""
    p = subprocess.run(["umount", d.root], stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    if p.returncode != 0:
        log("umount: %s; lazy unmount" % p.stdout.decode(errors="replace").strip())
        subprocess.run(["umount", "-l", d.root])
    d.cleanup()


def fill_inodes(path):
    """Creates empty files below path until the file system has no inode left; returns
    them."""
    os.makedirs(os.path.join(path, "fill"), exist_ok=True)
    made = []
    while True:
        f = os.path.join(path, "fill", "f%05d" % len(made))
        try:
            os.close(os.open(f, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644))
        except OSError as e:
            check(e.errno == errno.ENOSPC, "filling inodes stopped with %s", e)
            return made
        made.append(f)
        check(len(made) < 100000, "the file system does not run out of inodes")


def inode_cases(s):
    """(what, arrays, fields, the path the error must name), for 0 and for 1 free inode."""
    none = [
        ("a new folder, no inode for it", SOMA, dict(output=s + "/new/x", formats=["npz"]),
         s + "/new"),
        ("an existing folder, no inode for the temporary", SOMA,
         dict(output=s + "/x", formats=["npz"]), s + "/x.npz"),
    ]
    one = [
        ("a new folder takes the last inode, its temporary finds none", SOMA,
         dict(output=s + "/new2/x", formats=["npz"]), s + "/new2/x.npz"),
        ("the NPZ's temporary takes the last inode, the BVH's finds none", SOMA,
         dict(output=s + "/two", formats=["npz", "bvh"]), s + "/two.bvh"),
        ("overwrite of NPZ + BVH, the BVH's temporary finds none", SOMA,
         dict(output=s + "/old", formats=["npz", "bvh"], overwrite=True), s + "/old.bvh"),
    ]
    return none, one


@R.test
def test_tmpfs_no_inodes():
    """(c) a tmpfs out of inodes: folder and temporary creation fail with io_error naming the
    path; folders and temporaries made on the way are removed; then ok"""
    if in_namespace(test_tmpfs_no_inodes):
        return
    d = kxtest.Daemon()
    os.makedirs(d.root)
    why = mount_tmpfs(d.root, "nr_inodes=64")
    if why is not None:
        d.cleanup()
        kxtest.skip("no tmpfs to run out of inodes: %s" % why)
    try:
        log("tmpfs (2 MiB, 64 inodes) mounted on %s" % d.root)
        d.start()
        s = "full/inodes"
        r = export(d, SMALL, output=s + "/old", formats=["npz", "bvh"])
        check(r.get("ok") is True, "the small export failed: %s", r)
        old = {p: open(d.path(p), "rb").read() for p in r["paths"]}
        made = fill_inodes(d.root)
        none, one = inode_cases(s)
        for label, cases in (("0 inodes free", none), ("1 inode free", one)):
            if cases is one:
                os.remove(made.pop())
            st = os.statvfs(d.root)
            log("%s (statvfs says %d)" % (label, st.f_favail))
            for what, arrays, fields, named in cases:
                before = kxtest.snapshot(d.root)
                r = export(d, arrays, **fields)
                code, msg = kxtest.reply_error(r)
                log("%s -> %s" % (what, r.get("error", r)))
                check_equal(code, "io_error", what + ": code")
                check(named in msg and "No space left" in msg,
                      "%s: message %r does not name %s and the reason", what, msg, named)
                check(d.root not in msg, "%s: message %r shows the absolute root", what, msg)
                diff = kxtest.tree_diff(before, kxtest.snapshot(d.root))
                check(not diff, "%s: the root changed: %s", what, diff)
                check(not kxtest.temporaries(d.root), "%s: temporaries left", what)
        for p, content in old.items():
            with open(d.path(p), "rb") as f:
                check(f.read() == content, "%s changed although the overwrite failed", p)
        log("the overwrite's old files are intact: %s" % sorted(old))
        for f in made:
            os.remove(f)
        log("fillers removed: %d inodes free" % os.statvfs(d.root).f_favail)
        for what, arrays, fields, named in none + one:
            r = export(d, arrays, **fields)
            log("%s -> %s" % (what, r.get("paths") or r))
            check(r.get("ok") is True, "%s failed once inodes were back: %s", what, r)
            for p in r["paths"]:
                full = d.path(p)
                bad = (kxtest.validate_bvh(full, frames=T) if p.endswith(".bvh")
                       else kxtest.validate_npz(full))
                check(not bad, "%s: %s", p, bad)
        d.stop()
    except BaseException:
        d.kill()
        raise
    finally:
        unmount(d)


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--only":
        R.tests = [f for f in R.tests if f.__name__ == sys.argv[2]]
        check(len(R.tests) == 1, "no test %s" % sys.argv[2])
    sys.exit(R.run())

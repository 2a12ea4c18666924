"""Which kimodo_export the suite runs against: the source tree (client/python/src), or,
under the venv test (KX_PY_INSTALLED=1), the copy pip installed into the venv's
site-packages, not the source."""
import os
import sys
import sysconfig

import kimodo_export
from conftest import INSTALLED, SRC_DIR


def test_import_location():
    where = os.path.realpath(kimodo_export.__file__)
    print("kimodo_export %s imported from %s (sys.prefix %s)"
          % (kimodo_export.__version__, where, sys.prefix))
    if INSTALLED:
        purelib = os.path.realpath(sysconfig.get_paths()["purelib"])
        assert sys.prefix != sys.base_prefix, "not running in a venv"
        assert where.startswith(purelib + os.sep), "%s is not in %s" % (where, purelib)
        assert not where.startswith(os.path.realpath(SRC_DIR) + os.sep)
    else:
        assert where.startswith(os.path.realpath(SRC_DIR) + os.sep), where


def test_package_metadata():
    """the version the package says is the one its metadata (pyproject.toml) gives"""
    if INSTALLED:
        from importlib.metadata import version
        assert version("kimodo-export") == kimodo_export.__version__
    else:
        text = open(os.path.join(os.path.dirname(SRC_DIR), "pyproject.toml")).read()
        assert 'version = "%s"' % kimodo_export.__version__ in text

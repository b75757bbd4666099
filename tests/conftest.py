import shutil
import sys
from pathlib import Path

import pytest



@pytest.fixture(scope="session", autouse=True)
def fmu_source_cache(tmp_path_factory):
    """FMUs of the test session keep their shared source copies (fmus/runtime.py,
    shared_sources) in a session directory, not in the user's ~/.cache/ldevsim."""
    import os

    old = os.environ.get("LDEVSIM_CACHE_DIR")
    path = tmp_path_factory.mktemp("ldevsim_cache")
    os.environ["LDEVSIM_CACHE_DIR"] = str(path)
    yield path
    if old is None:
        os.environ.pop("LDEVSIM_CACHE_DIR", None)
    else:
        os.environ["LDEVSIM_CACHE_DIR"] = old


# --- C test FMUs (tests/cfmu) ---------------------------------------------

_TESTS_DIR = str(Path(__file__).resolve().parent)
if _TESTS_DIR not in sys.path:  # make tests/cfmu importable as ``cfmu`` in any import mode
    sys.path.insert(0, _TESTS_DIR)


@pytest.fixture(scope="session")
def c_fmus(tmp_path_factory):
    """Third-party-style C FMUs compiled with gcc (see tests/cfmu/build.py).

    Returns a ``cfmu.build.CFmus``: paths ``.lag``, ``.gain``, ``.lag3``,
    ``.lag_me`` (also ``c_fmus["lag"]`` ...), ``.dir``, and the builders
    ``.broken(variant, model="lag", *, name=None)`` and
    ``.build(model, *, fmi_version=None, kind="cs", broken=None, name=None)``.
    """
    if shutil.which("gcc") is None:
        pytest.skip("gcc is needed to build the C test FMUs")
    from cfmu.build import CFmus

    return CFmus(tmp_path_factory.mktemp("cfmu"))

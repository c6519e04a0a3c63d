import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = Path(__file__).resolve().parent / "fixtures"


@pytest.fixture(scope="session", autouse=True)
def _isolated_cache(tmp_path_factory):
    # Caches (V-HACD results, generated ground truth) go to a per-run folder, not the home.
    os.environ["GRASPME_CACHE"] = str(tmp_path_factory.mktemp("cache"))


@pytest.fixture(scope="session")
def catalog():
    from graspme_bench.objects.catalog import load_catalog

    return load_catalog()

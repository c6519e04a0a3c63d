"""What a generate request may ask for, at the edges of a subset (issue 45): every scene of a
subset, never one past its end, whichever way the count is given. Checked without generating."""

from pathlib import Path

import pytest

from graspme_bench.errors import GraspmeError
from graspme_bench.generate.request import Request, validate
from graspme_bench.specs.registry import get_split


@pytest.mark.parametrize("split, subset", [("part", "test"), ("simple", "train"), ("unseen", "val")])
def test_a_request_takes_a_whole_subset_and_not_one_scene_more(split, subset):
    size = get_split(split).subset_size(subset)
    validate(Request(split=split, seed=0, out=Path("x"), subsets=(subset,), scenes=size))
    validate(Request(split=split, seed=0, out=Path("x"), subset_scenes=((subset, size),)))
    for req in (Request(split=split, seed=0, out=Path("x"), subsets=(subset,), scenes=size + 1),
                Request(split=split, seed=0, out=Path("x"), subset_scenes=((subset, size + 1),))):
        with pytest.raises(GraspmeError, match=f"{size + 1} scenes are more than the {size} scenes of "
                                               f"{split}/{subset}"):
            validate(req)

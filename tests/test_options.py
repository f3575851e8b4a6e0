"""One unknown-key check (seam_extract.options) behind every options mapping: build-spec tables,
run configs, --set, the Python API's keywords, pair specs."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from seamgpt.seam_extract.options import check_keys, from_mapping


@dataclass
class _Opt:
    alpha: int = 1
    beta: str = "x"


def test_from_mapping_builds_the_dataclass_and_names_unknown_keys():
    assert from_mapping(_Opt, {"alpha": 3}, "[t]") == _Opt(alpha=3)
    assert from_mapping(_Opt, None, "[t]") == _Opt()
    with pytest.raises(ValueError, match=r"^\[t\]: unknown keys alpah, gamma; the known keys are alpha, beta$"):
        from_mapping(_Opt, {"alpah": 3, "gamma": 1}, "[t]")
    with pytest.raises(TypeError, match=r"^api: unknown option b; the known options are alpha, beta$"):
        check_keys({"b": 1}, ["beta", "alpha"], "api", error=TypeError, noun="option")


def test_every_options_mapping_refuses_a_misspelt_key_by_name(tmp_path):
    from seamgpt.infer.pairs import PairSpec
    from seamgpt.pipeline.spec import BuildSpec
    from seamgpt.train.config import RunConfig, named_run_config

    with pytest.raises(ValueError, match=r"\[remesh\]: unknown key max_face; the known keys are .*max_faces"):
        BuildSpec.from_dict({"name": "b", "remesh": {"max_face": 10}})
    with pytest.raises(ValueError, match=r"\[filters\]: unknown key min_face;"):
        BuildSpec.from_dict({"name": "b", "filters": {"min_face": 10}})
    with pytest.raises(ValueError, match=r"\[build\]: unknown key shard_row;"):
        BuildSpec.from_dict({"name": "b", "build": {"shard_row": 10}})
    with pytest.raises(ValueError, match=r"sources\[0\]: unknown key rot;"):
        BuildSpec.from_dict({"name": "b", "sources": [{"kind": "folder", "rot": "x"}]})
    with pytest.raises(ValueError, match=r"build spec \(top level\): unknown key filter;"):
        BuildSpec.from_dict({"name": "b", "filter": {}})
    d = named_run_config("tiny").to_dict()
    with pytest.raises(ValueError, match=r"train config: unknown key lrate;"):
        RunConfig.from_dict({**d, "train": {"lrate": 1.0}})
    with pytest.raises(ValueError, match=r"model config: unknown key encoders;"):
        RunConfig.from_dict({**d, "model": {**d["model"], "encoders": {}}})
    with pytest.raises(ValueError, match=r"pair spec: unknown key sample;"):
        PairSpec.from_dict({"data": "x", "sample": 3})

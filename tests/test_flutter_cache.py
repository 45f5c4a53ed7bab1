"""The open-loop flutter cache of a run's start-up (issue 11): cold, warm and uncached give the
same bits, a warm start searches nothing, the key holds the ROM and the search range, and a
corrupt file is one line naming it."""
import dataclasses

import pytest

from flutter_sim import flutter_cache
from flutter_sim.aeroelastic import AeroelasticModel
from flutter_sim.errors import InputError
from flutter_sim.flutter import find_flutter
from flutter_sim.scenario import OPEN_LOOP_SPEED_RANGE, Scenario, scenario_model

MODEL = scenario_model(Scenario())


def search():
    return find_flutter(lambda v: MODEL.state_matrices(v)[0], *OPEN_LOOP_SPEED_RANGE, mu=MODEL.params.mu)


def test_cold_warm_and_uncached_flutter_points_are_the_same_bits(tmp_path):
    direct = search()
    cold = flutter_cache.cached_open_loop_flutter(MODEL, OPEN_LOOP_SPEED_RANGE, search, str(tmp_path))

    def no_search():
        raise AssertionError("a warm start searched")

    warm = flutter_cache.cached_open_loop_flutter(MODEL, OPEN_LOOP_SPEED_RANGE, no_search, str(tmp_path))
    assert 0.3 < direct.flutter_speed < 0.6   # karpel1981 plain flap, Mach 0 (README table 0.4472)
    for field in dataclasses.fields(direct):
        assert getattr(direct, field.name) == getattr(cold, field.name) == getattr(warm, field.name), field.name


def test_the_key_holds_the_rom_the_section_and_the_range():
    other_mach = scenario_model(Scenario(mach=0.5))
    other_section = AeroelasticModel(dataclasses.replace(MODEL.params, mu=MODEL.params.mu * 1.01), MODEL.rom)
    keys = {flutter_cache.cache_path(flutter_cache.flutter_key(model, speed_range))
            for model, speed_range in ((MODEL, OPEN_LOOP_SPEED_RANGE), (MODEL, (0.1, 2.0)),
                                       (other_mach, OPEN_LOOP_SPEED_RANGE), (other_section, OPEN_LOOP_SPEED_RANGE))}
    assert len(keys) == 4


def test_a_corrupt_flutter_file_is_one_line_naming_it(tmp_path):
    path = flutter_cache.cache_path(flutter_cache.flutter_key(MODEL, OPEN_LOOP_SPEED_RANGE), str(tmp_path))
    with open(path, "w") as stream:
        stream.write("{not json")
    with pytest.raises(InputError) as error:
        flutter_cache.cached_open_loop_flutter(MODEL, OPEN_LOOP_SPEED_RANGE, search, str(tmp_path))
    assert path in str(error.value) and "\n" not in str(error.value)

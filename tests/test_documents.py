"""Reading hostile documents: every class the fuzzer found ends in one short InputError line."""

from __future__ import annotations

import json
import os
import time

import numpy as np
import pytest

from skintrack.documents import MAX_DEPTH, load_json, load_toml, load_yaml, open_npz, parse_xml, read_text
from skintrack.errors import MAX_PROBLEM, InputError


def _write(tmp_path, name, data):
    p = tmp_path / name
    (p.write_bytes if isinstance(data, bytes) else p.write_text)(data)
    return p


@pytest.mark.parametrize("name, text, loader", [
    ("deep.json", "[" * 100000 + "]" * 100000, load_json),
    ("deep.json", '{"a":' * 5000 + "1" + "}" * 5000, load_json),
    ("deep.toml", "a = " + "[" * 5000 + "]" * 5000, load_toml),
    ("deep.yaml", "- " * 20000 + "x", load_yaml),
    ("deep.yaml", "[" * 20000 + "]" * 20000, load_yaml),
])
def test_deep_nesting_is_refused_not_a_recursion_error(tmp_path, name, text, loader):
    with pytest.raises(InputError, match="nest"):
        loader(_write(tmp_path, name, text))


def test_nesting_within_the_recursion_limit_is_still_bounded(tmp_path):
    ok = "[" * MAX_DEPTH + "]" * MAX_DEPTH
    assert load_json(_write(tmp_path, "ok.json", ok)) is not None
    with pytest.raises(InputError, match=f"more than {MAX_DEPTH} levels"):
        load_json(_write(tmp_path, "deep.json", "[" + ok + "]"))


def test_numbers_python_cannot_convert_are_refused(tmp_path):
    with pytest.raises(InputError, match="not valid JSON"):
        load_json(_write(tmp_path, "big.json", '{"a": ' + "9" * 5000 + "}"))
    with pytest.raises(InputError, match="not valid TOML"):
        load_toml(_write(tmp_path, "big.toml", "a = " + "9" * 5000))


def test_an_alias_bomb_is_refused_quickly_with_a_short_message(tmp_path):
    lines = ['a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    lines += [f"a{i}: &a{i} [" + ",".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 9)]
    t0 = time.perf_counter()
    with pytest.raises(InputError, match="expands to more than") as err:
        load_yaml(_write(tmp_path, "bomb.yaml", "\n".join(lines) + "\n"))
    assert time.perf_counter() - t0 < 5.0 and len(str(err.value)) < 300
    with pytest.raises(InputError, match="refers to itself"):
        load_yaml(_write(tmp_path, "self.yaml", "a: &a [1, *a]\n"))
    assert load_yaml(_write(tmp_path, "fine.yaml", "d: &d {x: 1}\ne: *d\n")) == {"d": {"x": 1}, "e": {"x": 1}}


def test_text_that_is_not_utf8_names_the_byte(tmp_path):
    with pytest.raises(InputError, match=r"not UTF-8 text \(byte 3, line 2\)"):
        read_text(_write(tmp_path, "x.json", b'{\n"\xff"}'))


def test_a_device_or_an_oversized_file_is_not_read(tmp_path):
    link = tmp_path / "init.json"
    os.symlink("/dev/urandom", link)
    with pytest.raises(InputError, match="is not a file"):
        load_json(link)
    big = _write(tmp_path, "big.json", b" " * 100)
    with pytest.raises(InputError, match="more than"):
        read_text(big, limit=10)


def test_a_take_refuses_an_init_json_that_is_not_a_regular_file(tmp_path):
    from skintrack.take.layout import read_layout
    from tests.take.synthetic import make_take

    make_take(tmp_path, n_cameras=2)
    os.symlink("/dev/urandom", tmp_path / "init.json")
    with pytest.raises(InputError, match="init.json is not a regular file"):
        read_layout(tmp_path)


def test_xml_with_entities_or_an_unknown_encoding_is_refused(tmp_path):
    laughs = '<?xml version="1.0"?><!DOCTYPE l [<!ENTITY a "aaaa">]><calibration>&a;</calibration>'
    with pytest.raises(InputError, match="DTD or entities"):
        parse_xml(_write(tmp_path, "c.qca.txt", laughs))
    with pytest.raises(InputError, match="not valid XML"):
        parse_xml(_write(tmp_path, "e.qca.txt", '<?xml version="1.0" encoding="no-such"?><calibration/>'))


def test_a_text_file_given_as_a_motion_says_so(tmp_path):
    p = _write(tmp_path, "motion.npz", "frame,joint\n")
    with pytest.raises(InputError, match="not a numpy .npz archive"):
        open_npz(p, "motion file")


def test_messages_quote_an_excerpt_of_a_long_value():
    e = InputError(f"bad frame count '{'9' * 100000}'", "x.bvh")
    assert len(str(e)) < 200 and "(100002 characters)" in str(e)
    assert len(InputError(" ".join(["- "] * 10000)).problem) <= MAX_PROBLEM


def test_json_errors_give_line_and_column(tmp_path):
    with pytest.raises(InputError, match="line 2, column 1"):
        load_json(_write(tmp_path, "x.json", '{"a": 1,\n}'))
    assert load_json(_write(tmp_path, "ok.json", json.dumps({"a": [1, 2]}))) == {"a": [1, 2]}
    assert np.isfinite(load_json(_write(tmp_path, "n.json", "1e308")))

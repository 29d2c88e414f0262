import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.errors import ProtocolError
from hil.robot import rtde

P = rtde.PackageType


@pytest.mark.parametrize("name, kind", [
    ("timestamp", "DOUBLE"), ("actual_q", "VECTOR6D"), ("actual_TCP_pose", "VECTOR6D"),
    ("target_speed_fraction", "DOUBLE"), ("speed_scaling", "DOUBLE"), ("robot_mode", "INT32"),
    ("safety_mode", "INT32"), ("safety_status", "INT32"), ("safety_status_bits", "UINT32"),
    ("robot_status_bits", "UINT32"), ("runtime_state", "UINT32"), ("joint_mode", "VECTOR6INT32"),
    ("actual_digital_output_bits", "UINT64"), ("output_int_register_0", "INT32"),
    ("output_double_register_47", "DOUBLE"), ("output_bit_registers0_to_31", "UINT32"),
    ("input_int_register_23", "INT32"), ("payload_cog", "VECTOR3D"), ("output_bit_register_64", "BOOL"),
])
def test_output_types_follow_urs_table(name, kind):
    assert rtde.output_type(name) == kind


@pytest.mark.parametrize("name, kind", [
    ("speed_slider_mask", "UINT32"), ("speed_slider_fraction", "DOUBLE"), ("standard_digital_output", "UINT8"),
    ("input_int_register_0", "INT32"), ("input_double_register_22", "DOUBLE"),
    ("external_force_torque", "VECTOR6D"), ("input_bit_register_127", "BOOL"),
])
def test_input_types_follow_urs_table(name, kind):
    assert rtde.input_type(name) == kind


@pytest.mark.parametrize("name", ["no_such_variable", "output_int_register_48", "input_int_register_01",
                                  "output_bit_register_63", "actual_q ", ""])
def test_names_ur_does_not_have_have_no_type(name):
    assert rtde.output_type(name) is None


def test_outputs_cannot_be_written_as_inputs():
    assert rtde.input_type("actual_q") is None
    assert rtde.input_type("output_int_register_0") is None


def test_reader_splits_a_stream_at_package_boundaries_whatever_the_chunking():
    stream = (rtde.encode_protocol_request(2) + rtde.encode(P.GET_URCONTROL_VERSION)
              + rtde.encode_setup_inputs(["input_int_register_0"]))
    for cut in range(1, len(stream)):
        reader = rtde.PackageReader()
        out = reader.feed(stream[:cut]) + reader.feed(stream[cut:])
        assert [k for k, _ in out] == [P.REQUEST_PROTOCOL_VERSION, P.GET_URCONTROL_VERSION,
                                        P.CONTROL_PACKAGE_SETUP_INPUTS]
        assert reader.pending == 0


def test_a_size_below_the_header_is_a_protocol_error_naming_it():
    with pytest.raises(ProtocolError, match="size 2"):
        rtde.PackageReader().feed(b"\x00\x02U")


def test_ur_rtde_trailing_commas_are_dropped():
    assert rtde.decode_setup_inputs(b"input_int_register_0,input_double_register_0,") == (
        "input_int_register_0", "input_double_register_0")


def test_output_setup_carries_the_frequency_in_protocol_2_only():
    kind, payload = rtde.PackageReader().feed(rtde.encode_setup_outputs(["timestamp", "actual_q"], 125.0))[0]
    assert kind == P.CONTROL_PACKAGE_SETUP_OUTPUTS
    assert rtde.decode_setup_outputs(payload) == (125.0, ("timestamp", "actual_q"))
    _, v1 = rtde.PackageReader().feed(rtde.encode_setup_outputs(["timestamp"], None, protocol=1))[0]
    assert rtde.decode_setup_outputs(v1, protocol=1) == (None, ("timestamp",))


def test_setup_reply_and_version_round_trip():
    _, payload = rtde.PackageReader().feed(rtde.encode_setup_reply(P.CONTROL_PACKAGE_SETUP_INPUTS, 0,
                                                                   ["IN_USE", "DOUBLE"]))[0]
    assert rtde.decode_setup_reply(payload) == (0, ("IN_USE", "DOUBLE"))
    _, payload = rtde.PackageReader().feed(rtde.encode_version(5, 11, 1, 108318))[0]
    assert rtde.decode_version(payload) == (5, 11, 1, 108318)


def test_text_message_round_trips_in_both_protocols():
    for protocol in (1, 2):
        _, payload = rtde.PackageReader().feed(rtde.encode_text_message("hello", "test", 2, protocol))[0]
        text, source, level = rtde.decode_text_message(payload, protocol)
        assert (text, level) == ("hello", 2)
        assert source == ("test" if protocol == 2 else "")


def test_data_package_for_a_recipe_never_set_up_is_refused():
    recipe = rtde.Recipe(1, ("input_int_register_0",), ("INT32",))
    with pytest.raises(ProtocolError, match="recipe 7, which was never set up"):
        rtde.decode_data(b"\x07" + struct.pack(">i", 3), {1: recipe})


def test_data_package_of_the_wrong_size_is_refused():
    recipe = rtde.Recipe(1, ("input_int_register_0",), ("INT32",))
    with pytest.raises(ProtocolError, match="needs 4"):
        rtde.decode_data(b"\x01\x00\x00", {1: recipe})


def test_name_lists_over_the_controllers_limit_are_refused():
    with pytest.raises(ProtocolError, match="2048"):
        rtde.decode_setup_inputs(b"input_int_register_0," * 120)


types = st.sampled_from(sorted(rtde.TYPE_FORMATS))


def _value_for(kind):
    fmt = rtde.TYPE_FORMATS[kind]
    base = fmt[-1]
    one = {"?": st.booleans(), "B": st.integers(0, 255), "I": st.integers(0, 2**32 - 1),
           "Q": st.integers(0, 2**64 - 1), "i": st.integers(-2**31, 2**31 - 1),
           "d": st.floats(allow_nan=False)}[base]
    return st.tuples(*[one] * int(fmt[:-1])) if len(fmt) > 1 else one


@settings(max_examples=80)
@given(st.lists(types, min_size=1, max_size=8).flatmap(
    lambda ks: st.tuples(st.just(ks), st.tuples(*[_value_for(k) for k in ks]))))
def test_recipes_round_trip_every_type(case):
    kinds, values = case
    names = tuple(f"field_{i}" for i in range(len(kinds)))
    recipe = rtde.Recipe(3, names, tuple(kinds))
    _, payload = rtde.PackageReader().feed(rtde.encode_data(recipe, dict(zip(names, values, strict=True))))[0]
    got_recipe, got = rtde.decode_data(payload, {3: recipe})
    assert got_recipe is recipe
    assert tuple(got[n] for n in names) == values


DECODERS = [
    rtde.decode_protocol_request, rtde.decode_success, rtde.decode_version, rtde.decode_setup_inputs,
    rtde.decode_setup_outputs, lambda p: rtde.decode_setup_outputs(p, protocol=1), rtde.decode_setup_reply,
    lambda p: rtde.decode_setup_reply(p, with_recipe_id=False), rtde.decode_text_message,
    lambda p: rtde.decode_text_message(p, protocol=1),
    lambda p: rtde.decode_data(p, {1: rtde.Recipe(1, ("actual_q",), ("VECTOR6D",))}),
]


@settings(max_examples=300)
@given(st.binary(max_size=300), st.sampled_from(DECODERS))
def test_hostile_payloads_raise_only_protocol_errors(payload, decode):
    try:
        decode(payload)
    except ProtocolError:
        pass


@settings(max_examples=200)
@given(st.lists(st.binary(max_size=64), max_size=10))
def test_hostile_streams_raise_only_protocol_errors_and_never_lose_an_intact_prefix(chunks):
    reader = rtde.PackageReader()
    good = rtde.encode_protocol_request(2)
    assert reader.feed(good) == [(P.REQUEST_PROTOCOL_VERSION, b"\x00\x02")]
    try:
        for chunk in chunks:
            for kind, payload in reader.feed(chunk):
                assert 0 <= kind <= 255 and isinstance(payload, bytes)
    except ProtocolError:
        pass

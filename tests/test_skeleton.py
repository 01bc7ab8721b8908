"""The skeleton contract (issue 2 §2): presets, units, scale, offsets, and one structured error per bad field."""

import math

import jsonschema
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from omniskel.model.skeleton import (
    BONE_NAMES,
    HEIGHT_RANGE_M,
    JOINT_INDEX,
    MAX_BONE_M,
    REST_DIRECTIONS,
    Skeleton,
    SkeletonError,
    SkeletonSpec,
    presets,
    resolve_skeleton,
    skeleton_json_schema,
    spec_errors,
)

DEFAULT = presets()["default"]
ALL_BONES = DEFAULT.bone_length_dict()


def errors_of(data) -> list[dict]:
    with pytest.raises(SkeletonError) as info:
        resolve_skeleton(data)
    details = info.value.details
    assert details and all(d["loc"][0] == "skeleton" and isinstance(d["msg"], str) and d["msg"] for d in details)
    return details


def locs(data) -> list[list]:
    return [d["loc"] for d in errors_of(data)]


# ---- what resolves ----


@pytest.mark.parametrize("name", sorted(presets()))
def test_presets_resolve(name):
    skeleton = resolve_skeleton({"preset": name})
    assert skeleton.name == name
    assert np.array_equal(skeleton.offsets, presets()[name].offsets)
    assert HEIGHT_RANGE_M[0] <= skeleton.standing_height() <= HEIGHT_RANGE_M[1]
    assert (skeleton.bone_lengths[1:] > 0).all() and (skeleton.bone_lengths <= MAX_BONE_M).all()


def test_required_presets_exist_and_differ():
    assert {"default", "humanml3d"} <= set(presets()) and len(presets()) >= 4
    heights = {round(s.standing_height(), 3) for s in presets().values()}
    assert len(heights) == len(presets())


def test_no_skeleton_means_the_default_preset_but_an_empty_one_is_an_error():
    assert np.array_equal(resolve_skeleton(None).offsets, DEFAULT.offsets)
    assert np.array_equal(resolve_skeleton({"preset": "default"}).offsets, DEFAULT.offsets)
    assert "set a preset" in errors_of({})[0]["msg"]  # {} has neither a preset nor the 21 bones


def test_default_rest_pose_is_a_t_pose():
    rest = DEFAULT.rest_positions()
    j = JOINT_INDEX
    assert np.allclose(REST_DIRECTIONS[j["left_elbow"]], [1, 0, 0]) and np.allclose(
        REST_DIRECTIONS[j["right_wrist"]], [-1, 0, 0]
    )
    assert np.allclose(REST_DIRECTIONS[j["left_knee"]], [0, -1, 0]) and np.allclose(
        REST_DIRECTIONS[j["right_foot"]], [0, 0, 1]
    )
    assert rest[j["head"], 1] == rest[:, 1].max() and rest[j["left_wrist"], 0] > 0 > rest[j["right_wrist"], 0]


def test_bones_override_the_preset_and_units_cm():
    skeleton = resolve_skeleton({"units": "cm", "preset": "default", "bone_lengths": {"left_knee": 45.0}})
    assert skeleton.bone_length_dict()["left_knee"] == pytest.approx(0.45)
    assert skeleton.bone_length_dict()["right_knee"] == pytest.approx(ALL_BONES["right_knee"])
    assert skeleton.name == "custom"
    in_cm = resolve_skeleton({"units": "cm", "bone_lengths": {b: 100 * v for b, v in ALL_BONES.items()}})
    assert np.allclose(in_cm.offsets, DEFAULT.offsets)


def test_full_skeleton_without_preset():
    skeleton = resolve_skeleton({"bone_lengths": ALL_BONES})
    assert np.allclose(skeleton.offsets, DEFAULT.offsets) and skeleton.name == "custom"


def test_scale_scales_the_preset_but_not_given_bones():
    skeleton = resolve_skeleton({"preset": "default", "scale": 1.2, "bone_lengths": {"head": 0.1}})
    lengths = skeleton.bone_length_dict()
    assert lengths["left_knee"] == pytest.approx(1.2 * ALL_BONES["left_knee"])
    assert lengths["head"] == pytest.approx(0.1)
    assert skeleton.standing_height() > DEFAULT.standing_height()


def test_offsets_fix_length_and_direction():
    vector = [0.05, -0.38, 0.08]
    skeleton = resolve_skeleton({"preset": "default", "offsets": {"left_knee": vector}})
    assert np.allclose(skeleton.offsets[JOINT_INDEX["left_knee"]], vector)
    in_cm = resolve_skeleton({"units": "cm", "preset": "default", "offsets": {"left_knee": [100 * v for v in vector]}})
    assert np.allclose(in_cm.offsets, skeleton.offsets)
    # with a length too (within 1 %): the length wins, the offset gives the direction
    both = resolve_skeleton(
        {"preset": "default", "bone_lengths": {"left_knee": 0.39}, "offsets": {"left_knee": vector}}
    )
    offset = both.offsets[JOINT_INDEX["left_knee"]]
    assert np.linalg.norm(offset) == pytest.approx(0.39)
    assert np.allclose(offset / np.linalg.norm(offset), np.array(vector) / np.linalg.norm(vector))


def test_spec_model_goes_through_the_same_validation():
    spec = SkeletonSpec(preset="child", scale=1.1)
    assert np.allclose(resolve_skeleton(spec).offsets, 1.1 * presets()["child"].offsets)
    assert locs(SkeletonSpec(preset="default", bone_lengths={"left_knee": -1.0})) == [
        ["skeleton", "bone_lengths", "left_knee"]
    ]


# ---- every kind of bad input: a SkeletonError naming the field ----

BAD = [
    ({"preset": "default", "bone_lengths": {"left_tail": 0.1}}, ["bone_lengths", "left_tail"], "unknown bone"),
    ({"preset": "default", "bone_lengths": {"pelvis": 0.1}}, ["bone_lengths", "pelvis"], "unknown bone"),
    ({"bone_lengths": {"left_knee": 0.4}}, ["bone_lengths"], "missing: left_hip"),
    ({"preset": "default", "bone_lengths": {"left_knee": "0.4"}}, ["bone_lengths", "left_knee"], "finite number"),
    ({"preset": "default", "bone_lengths": {"left_knee": True}}, ["bone_lengths", "left_knee"], "finite number"),
    ({"preset": "default", "bone_lengths": {"left_knee": None}}, ["bone_lengths", "left_knee"], "finite number"),
    ({"preset": "default", "bone_lengths": {"left_knee": [0.4]}}, ["bone_lengths", "left_knee"], "finite number"),
    ({"preset": "default", "bone_lengths": {"left_knee": math.nan}}, ["bone_lengths", "left_knee"], "finite number"),
    ({"preset": "default", "bone_lengths": {"left_knee": math.inf}}, ["bone_lengths", "left_knee"], "finite number"),
    ({"preset": "default", "bone_lengths": {"left_knee": -math.inf}}, ["bone_lengths", "left_knee"], "finite number"),
    ({"preset": "default", "bone_lengths": {"left_knee": 10**400}}, ["bone_lengths", "left_knee"], "finite number"),
    ({"preset": "default", "bone_lengths": {"left_knee": 0}}, ["bone_lengths", "left_knee"], "> 0"),
    ({"preset": "default", "bone_lengths": {"left_knee": -0.4}}, ["bone_lengths", "left_knee"], "> 0"),
    ({"preset": "default", "bone_lengths": {"left_knee": 1.6}}, ["bone_lengths", "left_knee"], "1.5 m limit"),
    ({"units": "cm", "preset": "default", "bone_lengths": {"neck": 151}}, ["bone_lengths", "neck"], "1.5 m limit"),
    ({"preset": "default", "bone_lengths": []}, ["bone_lengths"], "must be an object"),
    ({"preset": "default", "offsets": {"left_knee": [0.0, -0.4]}}, ["offsets", "left_knee"], "3 numbers"),
    ({"preset": "default", "offsets": {"left_knee": [0.0, -0.4, 0.0, 0.0]}}, ["offsets", "left_knee"], "3 numbers"),
    ({"preset": "default", "offsets": {"left_knee": 0.4}}, ["offsets", "left_knee"], "3 numbers"),
    ({"preset": "default", "offsets": {"left_knee": "0,-1,0"}}, ["offsets", "left_knee"], "3 numbers"),
    ({"preset": "default", "offsets": {"left_knee": [0.0, 0.0, 0.0]}}, ["offsets", "left_knee"], "zero length"),
    ({"preset": "default", "offsets": {"left_knee": [0.0, math.nan, 0.0]}}, ["offsets", "left_knee"], "finite"),
    ({"preset": "default", "offsets": {"left_knee": [0.0, "x", 0.0]}}, ["offsets", "left_knee"], "finite"),
    ({"preset": "default", "offsets": {"left_knee": [0.0, -2.0, 0.0]}}, ["offsets", "left_knee"], "1.5 m limit"),
    ({"preset": "default", "offsets": {"left_knee": [1e300, 1e300, 0.0]}}, ["offsets", "left_knee"], "1.5 m limit"),
    ({"preset": "default", "offsets": {"left_tail": [0.0, -0.4, 0.0]}}, ["offsets", "left_tail"], "unknown bone"),
    ({"preset": "default", "offsets": [[0.0, -0.4, 0.0]]}, ["offsets"], "must be an object"),
    (
        {"preset": "default", "bone_lengths": {"left_knee": 0.40}, "offsets": {"left_knee": [0.0, -0.41, 0.0]}},
        ["offsets", "left_knee"],
        "disagrees",
    ),
    ({"preset": "giant"}, ["preset"], "unknown preset"),
    ({"preset": 3}, ["preset"], "unknown preset"),
    ({"preset": "default", "scale": 0}, ["scale"], "> 0"),
    ({"preset": "default", "scale": -1.0}, ["scale"], "> 0"),
    ({"preset": "default", "scale": math.nan}, ["scale"], "> 0"),
    ({"preset": "default", "scale": "2"}, ["scale"], "> 0"),
    ({"preset": "default", "scale": True}, ["scale"], "> 0"),
    ({"bone_lengths": ALL_BONES, "scale": 2.0}, ["scale"], "without a preset"),
    ({"preset": "default", "units": "mm"}, ["units"], "'m' or 'cm'"),
    ({"preset": "default", "bones": {}}, ["bones"], "unknown field"),
    ({"preset": "default", "scale": 0.2}, [], "standing height"),
    ({"preset": "tall_adult", "scale": 2.5}, [], "standing height"),
    ({"units": "cm", "bone_lengths": ALL_BONES}, [], "standing height"),  # metres given as centimetres
]


@pytest.mark.parametrize(("data", "loc", "message"), BAD)
def test_bad_input_names_the_field(data, loc, message):
    details = errors_of(data)
    assert [d["loc"] for d in details] == [["skeleton", *loc]]
    assert message in details[0]["msg"]


@pytest.mark.parametrize("data", [[1, 2], "default", 3, True])
def test_not_an_object(data):
    assert locs(data) == [["skeleton"]]


def test_every_problem_is_listed_at_once():
    found = locs(
        {
            "units": "feet",
            "preset": "default",
            "scale": -2,
            "bone_lengths": {"left_knee": -1, "tail": 0.1},
            "offsets": {"head": [0, 0]},
        }
    )
    assert sorted(map(tuple, found)) == sorted(
        [
            ("skeleton", "units"),
            ("skeleton", "scale"),
            ("skeleton", "bone_lengths", "left_knee"),
            ("skeleton", "bone_lengths", "tail"),
            ("skeleton", "offsets", "head"),
        ]
    )


def test_limits_are_inclusive_where_documented():
    resolve_skeleton({"preset": "default", "bone_lengths": {"left_shoulder": MAX_BONE_M}})  # long, but allowed
    agree = {"preset": "default", "bone_lengths": {"left_knee": 0.40}, "offsets": {"left_knee": [0, -0.4039, 0]}}
    resolve_skeleton(agree)  # 0.98 % off: accepted


def test_pydantic_layer_rejects_non_numbers_instead_of_coercing():
    """The service validates SkeletonSpec first; it must not turn "0.4" or true into numbers."""
    for data, loc in [
        ({"bone_lengths": {"left_knee": "0.4"}}, ["bone_lengths", "left_knee"]),
        ({"scale": True}, ["scale"]),
        ({"offsets": {"left_knee": ["0", -0.4, 0]}}, ["offsets", "left_knee", "0"]),
        ({"offsets": {"left_knee": [0, -0.4]}}, ["offsets", "left_knee"]),
    ]:
        with pytest.raises(ValidationError) as info:
            SkeletonSpec.model_validate(data)
        (error,) = spec_errors(info.value)
        assert error["loc"][: len(loc)] == loc
    assert SkeletonSpec.model_validate({"offsets": {"left_knee": [0, -0.4, 0]}, "scale": 2}).scale == 2.0


# ---- anything JSON-like: a Skeleton or a SkeletonError, nothing else ----

json_scalars = (
    st.none()
    | st.booleans()
    | st.integers()
    | st.integers(min_value=10**300, max_value=10**400)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8)
)
json_values = st.recursive(
    json_scalars, lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
)
bone_keys = st.sampled_from([*BONE_NAMES, "pelvis", "tail"]) | st.text(max_size=6)
lengths = st.floats(-0.5, 2.0) | st.floats(0.01, 0.6) | json_values
vectors = st.lists(st.floats(-1.0, 1.0) | json_scalars, min_size=0, max_size=4) | json_values
skeleton_like = st.fixed_dictionaries(
    {},
    optional={
        "units": st.sampled_from(["m", "cm"]) | json_values,
        "preset": st.sampled_from(sorted(presets())) | json_values,
        "scale": st.floats(0.0, 3.0) | json_values,
        "bone_lengths": st.dictionaries(bone_keys, lengths, max_size=22) | json_values,
        "offsets": st.dictionaries(bone_keys, vectors, max_size=6) | json_values,
        "extra": json_values,
    },
)


def check_resolved(skeleton: Skeleton) -> None:
    lengths = skeleton.bone_lengths[1:]
    assert np.isfinite(skeleton.offsets).all() and (lengths > 0).all() and (lengths <= MAX_BONE_M * 1.0001).all()
    assert HEIGHT_RANGE_M[0] <= skeleton.standing_height() <= HEIGHT_RANGE_M[1]


@settings(max_examples=400, deadline=None)
@given(json_values | skeleton_like)
def test_any_json_gives_a_skeleton_or_a_skeleton_error(data):
    try:
        skeleton = resolve_skeleton(data)
    except SkeletonError as exc:
        assert exc.details
        for detail in exc.details:
            assert detail["loc"][0] == "skeleton" and isinstance(detail["msg"], str)
        str(exc)
    else:
        check_resolved(skeleton)


@settings(max_examples=100, deadline=None)
@given(skeleton_like)
def test_spec_model_then_resolve_never_raises_anything_else(data):
    """The service path: SkeletonSpec first (pydantic errors), then resolve_skeleton (SkeletonError)."""
    try:
        spec = SkeletonSpec.model_validate(data)
    except ValidationError as exc:
        assert spec_errors(exc)
        return
    try:
        check_resolved(resolve_skeleton(spec))
    except SkeletonError as exc:
        assert exc.details


# ---- the published JSON Schema ----


def test_json_schema_is_valid_and_documents_the_bones():
    schema = skeleton_json_schema()
    validator_class = jsonschema.validators.validator_for(schema)
    validator_class.check_schema(schema)
    validator = validator_class(schema)
    for example in schema["examples"]:
        validator.validate(example)
        resolve_skeleton(example)  # the schema's examples are real, valid skeletons
    props = schema["properties"]
    assert props["bone_lengths"]["propertyNames"]["enum"] == list(BONE_NAMES)
    assert props["offsets"]["propertyNames"]["enum"] == list(BONE_NAMES)
    assert all(bone in schema["description"] for bone in BONE_NAMES)
    assert set(props) == {"units", "preset", "scale", "bone_lengths", "offsets", "rig_id"}
    assert all(props[name].get("description") for name in props)


def test_a_rig_id_is_only_resolved_by_the_service():
    with pytest.raises(SkeletonError) as err:  # the CLI and the dataset have no registered rigs
        resolve_skeleton({"rig_id": "rig_" + "0" * 32})
    assert err.value.details[0]["loc"] == ["skeleton", "rig_id"] and "POST /v1/rigs" in err.value.details[0]["msg"]


@pytest.mark.parametrize(
    "data",
    [
        {"bone_lengths": {"tail": 0.1}},
        {"bone_lengths": {"left_knee": 0}},
        {"bone_lengths": {"left_knee": "0.4"}},
        {"offsets": {"left_knee": [0, 1]}},
        {"preset": "giant"},
        {"scale": 0},
        {"units": "mm"},
        {"bones": {}},
    ],
)
def test_json_schema_rejects_what_resolve_rejects(data):
    schema = skeleton_json_schema()
    assert not jsonschema.validators.validator_for(schema)(schema).is_valid(data)
    errors_of(data)

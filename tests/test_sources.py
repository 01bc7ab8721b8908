"""Source readers on real corpus files from ../shared/data (unpacked once per session), a handful of clips each."""

import csv
import io
import itertools
import json
import tarfile
from pathlib import Path

import numpy as np
import pytest

from omniskel.model.dataset.readers import FPS, READERS, SourceError
from omniskel.model.dataset.sanity import clip_problem
from omniskel.model.dataset.standardize import align
from omniskel.model.skeleton import JOINT_INDEX

from .conftest import CORPUS, SHARED

DATA = SHARED / "data"
HUMANML3D = DATA / "humanml3d_sample"


@pytest.fixture(scope="session")
def corpora(tmp_path_factory) -> Path:
    """The four extra corpora's tarballs unpacked into one folder (hdm05/, deepmimic/, amp_cmu/, ase_sword_shield/)."""
    out = tmp_path_factory.mktemp("corpora")
    for name in ("hdm05", "deepmimic", "amp_cmu", "ase_sword_shield"):
        with tarfile.open(DATA / name / f"{name}.tar.xz", "r:xz") as tar:
            tar.extractall(out, filter="data")
    return out


def first(reader: str, root: Path, n: int = 3) -> list:
    return list(itertools.islice(READERS[reader](root), n))


def index(path: Path) -> dict[str, dict]:
    with path.open(newline="") as f:
        return {row["path"]: row for row in csv.DictReader(f)}


def assert_a_standing_person(positions: np.ndarray) -> None:
    """Frame 0 of a clip that starts upright: 1.3–2 m tall, head above pelvis above ankles, left side at +X
    once turned to face +Z, toes ahead of the ankles."""
    pose = align(positions)[0]
    j = JOINT_INDEX
    assert 1.3 < pose[:, 1].max() - pose[:, 1].min() < 2.0
    assert pose[j["head"], 1] > pose[j["pelvis"], 1] > pose[j["left_knee"], 1] > pose[j["left_ankle"], 1]
    assert (
        pose[j["left_hip"], 0] > pose[j["right_hip"], 0] and pose[j["left_shoulder"], 0] > pose[j["right_shoulder"], 0]
    )
    for side in ("left", "right"):
        assert pose[j[f"{side}_foot"], 2] > pose[j[f"{side}_ankle"], 2]


def frames_at_fps(frames: int, fps: float) -> int:
    return int(np.floor((frames - 1) / fps * FPS + 1e-6)) + 1


def test_asf_amc_reads_hdm05_with_its_own_split_and_units(corpora):
    rows = index(corpora / "hdm05" / "clips.csv")
    clips = first("asf_amc", corpora / "hdm05" / "test" / "10", 2) + first(
        "asf_amc", corpora / "hdm05" / "train" / "10", 2
    )
    for clip in clips:
        row = next(r for p, r in rows.items() if p.endswith(clip.name))
        assert clip.label == row["motion_name"] == "squat1Reps"
        assert clip.positions.shape == (frames_at_fps(int(row["frames"]), 120), 22, 3)
        assert clip.problem is None
        assert_a_standing_person(clip.positions)
    whole = first("asf_amc", corpora / "hdm05", 1)[0]
    assert whole.split == "test" and whole.name.startswith("test/")  # the source's train/test folders, by actor


def test_asf_amc_reads_the_upper_case_amc_file(corpora):
    clips = [c for c in READERS["asf_amc"](corpora / "hdm05" / "train" / "9") if c.name.endswith(".AMC")]
    assert len(clips) == 1 and clips[0].label == "sneak2StepsLStart"


def test_asf_amc_error_names_the_file(corpora, tmp_path):
    folder = tmp_path / "1"
    folder.mkdir()
    (folder / "HDM_bd.asf").write_bytes((corpora / "hdm05" / "train" / "1" / "HDM_bd.asf").read_bytes())
    good = next((corpora / "hdm05" / "train" / "1").glob("HDM_bd_*.amc")).read_bytes()
    (folder / "HDM_bd_broken_001_120.amc").write_bytes(good.replace(b"lowerback", b"lowerbock", 1))
    with pytest.raises(SourceError, match=r"HDM_bd_broken_001_120\.amc: line \d+: 'lowerbock"):
        list(READERS["asf_amc"](tmp_path))


def test_deepmimic_and_amp_backflip_are_the_same_motion(corpora):
    """The corpora READMEs: DeepMimic's backflip is AMP's (Y up vs Z up); read by two readers they must agree."""
    deepmimic = next(c for c in READERS["deepmimic"](corpora / "deepmimic") if c.label == "backflip")
    amp = next(c for c in READERS["poselib"](corpora / "amp_cmu") if c.label == "backflip")
    assert deepmimic.positions.shape == amp.positions.shape == (frames_at_fps(29, 16), 22, 3)
    assert np.abs(deepmimic.positions - amp.positions).max() < 1e-4


def test_deepmimic_clips(corpora):
    rows = index(corpora / "deepmimic" / "clips.csv")
    for clip in first("deepmimic", corpora / "deepmimic", 20):
        row = rows[clip.name]
        assert clip.label == row["action"]
        assert 0 <= float(row["seconds"]) - (len(clip.positions) - 1) / FPS < 1 / FPS + 1e-6
        assert clip.problem is None, clip.name
    walk = next(c for c in READERS["deepmimic"](corpora / "deepmimic") if c.label == "walk")
    assert_a_standing_person(walk.positions)


def test_amp_and_ase_clips(corpora):
    for folder, label_column in (("amp_cmu", "action"), ("ase_sword_shield", "clip")):
        rows = index(corpora / folder / "clips.csv")
        for clip in first("poselib", corpora / folder, 4):
            assert clip.label == rows[clip.name][label_column]
            assert clip.positions.shape[0] == frames_at_fps(
                int(rows[clip.name]["frames"]), float(rows[clip.name]["fps"])
            )
            assert clip.problem is None, clip.name
    walk = next(c for c in READERS["poselib"](corpora / "amp_cmu") if c.label == "walk")
    assert_a_standing_person(walk.positions)


def test_ase_duplicates_are_read_once(corpora):
    rows = index(corpora / "ase_sword_shield" / "clips.csv")
    names = [c.name for c in READERS["poselib"](corpora / "ase_sword_shield")]
    assert sorted(names) == sorted(p for p, r in rows.items() if not r["identical_to"])


def test_poselib_refuses_a_pickle(corpora, tmp_path):
    (tmp_path / "x.json").write_text((corpora / "amp_cmu" / "motions" / "amp_humanoid_walk.json").read_text())
    np.save(tmp_path / "x.npy", np.array([{"rotation": 1}], dtype=object), allow_pickle=True)
    (tmp_path / "x.npy").rename(tmp_path / "x.npz")
    with pytest.raises(SourceError, match=r"x\.npz: not a readable poselib clip"):
        list(READERS["poselib"](tmp_path))


def humanml3d_copy(tmp_path: Path, texts: str, splits: dict[str, str]) -> Path:
    root = tmp_path / "HumanML3D"
    (root / "new_joints").mkdir(parents=True)
    (root / "texts").mkdir()
    (root / "new_joints" / "012314.npy").symlink_to(HUMANML3D / "new_joints" / "012314.npy")
    (root / "texts" / "012314.txt").write_text(texts)
    for split, ids in splits.items():
        (root / f"{split}.txt").write_text(ids)
    return root


def test_humanml3d_layout(tmp_path):
    joints = np.load(HUMANML3D / "new_joints" / "012314.npy")
    texts = (
        "a person walks forward.#a/DET person/NOUN walk/VERB forward/ADV#0.0#0.0\n"
        "someone strolls ahead.#someone/PRON stroll/VERB ahead/ADV#0.0#0.0\n"
        "the person stops.#the/DET person/NOUN stop/VERB#2.5#5.0\n"
    )
    root = humanml3d_copy(tmp_path, texts, {"train": "000001\n", "test": "012314\n"})
    (root / "new_joints" / "M012314.npy").symlink_to(HUMANML3D / "new_joints" / "012314.npy")  # its mirror: skipped
    clips = list(READERS["humanml3d"](root))
    assert [c.name for c in clips] == ["012314", "012314#50-100"]
    whole, segment = clips
    assert whole.captions == ("a person walks forward.", "someone strolls ahead.") and whole.label == ""
    assert segment.captions == ("the person stops.",)
    assert whole.split == segment.split == "test"
    np.testing.assert_array_equal(whole.positions, joints)
    np.testing.assert_array_equal(segment.positions, joints[50:100])
    assert whole.problem is None


def test_humanml3d_bad_texts_line_names_the_file(tmp_path):
    root = humanml3d_copy(tmp_path, "a person walks#a/DET\n", {})
    with pytest.raises(SourceError, match=r"012314\.txt: line 1 is not caption#tokens#start#end"):
        list(READERS["humanml3d"](root))


@pytest.fixture(scope="session")
def bvh_files(tmp_path_factory) -> Path:
    """The first few Bandai BVH files of the corpus tarball (any rig: the folder reader maps it by name)."""
    out = tmp_path_factory.mktemp("bvh")
    with tarfile.open(CORPUS, "r:xz") as tar:
        members = (m for m in tar if m.name.endswith(".bvh"))
        for member in itertools.islice(members, 3):
            (out / Path(member.name).name).write_bytes(tar.extractfile(member).read())
    return out


def test_bvh_folder_with_captions_jsonl(bvh_files, tmp_path):
    files = sorted(p.name for p in bvh_files.glob("*.bvh"))
    for name in files:
        (tmp_path / name).symlink_to(bvh_files / name)
    lines = [{"file": files[0], "captions": ["a person waves goodbye", "someone says bye"]},
             {"file": files[1], "captions": ["a person walks to the left"], "start_s": 0.5, "end_s": 1.5}]  # fmt: skip
    (tmp_path / "captions.jsonl").write_text("".join(json.dumps(line) + "\n" for line in lines))
    clips = {c.name: c for c in READERS["bvh"](tmp_path)}
    assert set(clips) == {files[0], f"{files[1]}#10-30", files[2]}
    assert clips[files[0]].captions == ("a person waves goodbye", "someone says bye")
    assert clips[f"{files[1]}#10-30"].positions.shape == (20, 22, 3)
    assert clips[files[2]].captions == () and clips[files[2]].label == Path(files[2]).stem.rsplit("_", 1)[0]
    for clip in clips.values():
        assert clip.problem is None
    assert_a_standing_person(clips[files[0]].positions)


def test_bvh_folder_with_captions_csv(bvh_files, tmp_path):
    name = sorted(p.name for p in bvh_files.glob("*.bvh"))[0]
    (tmp_path / name).symlink_to(bvh_files / name)
    table = io.StringIO()
    csv.writer(table).writerows([["file", "captions", "start_s", "end_s"], [name, "waves | says bye", "", ""]])
    (tmp_path / "captions.csv").write_text(table.getvalue())
    (clip,) = READERS["bvh"](tmp_path)
    assert clip.name == name and clip.captions == ("waves", "says bye")


def test_bvh_folder_captions_naming_a_missing_file(bvh_files, tmp_path):
    (tmp_path / "captions.jsonl").write_text('{"file": "nope.bvh", "captions": ["x"]}\n')
    with pytest.raises(SourceError, match=r"captions\.jsonl: names files that are not in the folder: nope\.bvh"):
        list(READERS["bvh"](tmp_path))


def test_sanity_checks():
    clip = np.load(HUMANML3D / "new_joints" / "012314.npy").astype(np.float64)
    assert clip_problem(clip, FPS) is None
    nan = clip.copy()
    nan[3, 5, 1] = np.nan
    assert "NaN" in clip_problem(nan, FPS)
    jump = clip.copy()
    jump[10:, 21] += [0.0, 0.0, 0.01]  # the wrist alone moves 1 cm: its 25 cm bone stretches by 4 %, kept
    assert clip_problem(jump, FPS) is None
    jump[10:, 21] += [0.0, 0.0, 0.02]  # 3 cm: 12 %
    assert "drift" in clip_problem(jump, FPS)
    teleport = clip.copy()
    teleport[10:] += [1.0, 0.0, 0.0]  # the whole body jumps 1 m in one frame: bones keep their length
    assert "more than a leg is long" in clip_problem(teleport, FPS)
    assert clip_problem(teleport[::2], FPS / 2) is None  # 1 m in a frame of 1/10 s: 0.5 m in 1/20 s, kept


def test_bone_drift_is_measured_on_the_source_rig(corpora):
    """HDM05's canonical neck → head spans two ASF segments and bends (5.6 % in this clip): no glitch."""
    clip = next(c for c in READERS["asf_amc"](corpora / "hdm05" / "train" / "1") if c.name.endswith("002_120.amc"))
    assert clip.problem is None
    assert "drift" in clip_problem(clip.positions, FPS)


def test_quick_build_from_sources(corpora, bvh_files, tmp_path, capsys):
    """`omniskel data build --source KIND=DIR …`: default readers, own captions else labels, splits by clip where
    a source has none (never by window), licences and counts per source, split and action in the card, a clip
    failing the sanity checks skipped and listed."""
    from omniskel.cli import main

    texts = "a person walks forward.#a/DET#0.0#0.0\nthe person stops.#the/DET#2.5#5.0\n"
    hml = humanml3d_copy(tmp_path, texts, {"train": "012314\n"})
    broken = np.load(HUMANML3D / "new_joints" / "012314.npy")
    broken[40, 3] = np.nan
    np.save(hml / "new_joints" / "000001.npy", broken)
    deepmimic = tmp_path / "deepmimic"
    (deepmimic / "motions").mkdir(parents=True)
    (deepmimic / "characters").symlink_to(corpora / "deepmimic" / "characters")
    for action in ("cartwheel", "dance_a", "walk", "jump", "punch"):
        name = f"humanoid3d_{action}.txt"
        (deepmimic / "motions" / name).symlink_to(corpora / "deepmimic" / "motions" / name)
    out = tmp_path / "built"
    flags = ["--source", f"humanml3d={hml}", "--source", f"deepmimic={deepmimic}", "--source", f"bvh={bvh_files}"]
    assert main(["data", "build", *flags, "--out", str(out), "--quiet"]) == 0
    card = json.loads((out / "card.json").read_text())
    assert list(card["sources"]) == ["humanml3d", "deepmimic", "bvh"]
    assert card["sources"]["humanml3d"]["skipped"] == {"000001": "NaN or infinite positions"}
    assert card["sources"]["humanml3d"]["motions"]["train"] == {"": 4}  # 2 clips (whole, segment) × mirrored
    assert card["sources"]["deepmimic"]["clips_read"] == 5
    motions = {split: json.loads((out / split / "motions.json").read_text()) for split in ("train", "val", "test")}
    clips_in = {split: {(m["corpus"], m["source"]) for m in ms} for split, ms in motions.items()}
    assert not clips_in["train"] & clips_in["test"] and not clips_in["train"] & clips_in["val"]
    by_source = {(m["corpus"], m["source"]): m for ms in motions.values() for m in ms if not m["mirrored"]}
    assert by_source[("humanml3d", "012314")]["captions"] == ["a person walks forward."]
    assert "cartwheel" in " ".join(by_source[("deepmimic", "motions/humanoid3d_cartwheel.txt")]["captions"])
    assert "'dance a'" in by_source[("deepmimic", "motions/humanoid3d_dance_a.txt")]["captions"][0]
    card_text = (out / "DATASET_CARD.md").read_text()
    assert "`000001`: NaN or infinite positions" in card_text and "### deepmimic" in card_text
    assert "not stated: check the corpus's own terms" in card_text


def test_a_source_that_cannot_be_read_stops_the_build_with_one_line(tmp_path, capsys):
    from omniskel.cli import main

    root = humanml3d_copy(tmp_path, "a person walks\n", {})
    with pytest.raises(SystemExit) as stop:
        main(["data", "build", "--source", f"humanml3d={root}", "--out", str(tmp_path / "out"), "--quiet"])
    message = str(stop.value)
    assert message.count("\n") == 0 and "012314.txt: line 1 is not caption#tokens#start#end" in message
    with pytest.raises(SystemExit, match="--source 'nope': expected KIND=DIR"):
        main(["data", "build", "--source", "nope", "--source", "x=y", "--out", str(tmp_path / "out"), "--quiet"])


def test_split_by_clip_is_deterministic_and_keeps_segments_together():
    from omniskel.model.dataset.build import split_by_clip

    names = [f"clip_{i:03d}.bvh" for i in range(400)]
    splits = [split_by_clip(n) for n in names]
    assert splits == [split_by_clip(n) for n in names]
    share = {s: splits.count(s) / len(names) for s in ("train", "val", "test")}
    assert 0.05 < share["test"] < 0.15 and 0.02 < share["val"] < 0.09
    assert all(split_by_clip(f"{n}#10-30") == split_by_clip(n) for n in names[:50])


@pytest.mark.slow
def test_mixed_build(tmp_path):
    """The full mix of configs/data/mix.yaml (five corpora, about two minutes on two cores)."""
    from omniskel.model.dataset.build import build_dataset

    from .conftest import ROOT

    card = build_dataset(ROOT / "configs" / "data" / "mix.yaml", tmp_path, progress=False)
    assert set(card["sources"]) == {"bandai", "hdm05", "deepmimic", "amp", "ase"}
    assert card["sources"]["bandai"]["clips_read"] == 3076 and card["sources"]["hdm05"]["clips_read"] == 288
    assert card["sources"]["hdm05"]["motions"]["test"]  # HDM05's own test actors
    assert card["sources"]["deepmimic"]["excluded"] == ["motions/humanoid3d_backflip.txt"]

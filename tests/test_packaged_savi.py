"""The SAVi shipped in the package, which `make demo` starts from: it fits configs/cpu/ (so the shipped world-model and
decoder configs train on top of it), reads pixels only, and binds the objects of held-out simulator scenes."""

from lerobot_slotwm.checkpoints import read_config
from lerobot_slotwm.pipeline.commands import PACKAGED_SAVI, config_value
from lerobot_slotwm.quality.savi_report import savi_report


def test_the_packaged_savi_has_the_architecture_of_the_shipped_configs():
    packaged = read_config(PACKAGED_SAVI, str(PACKAGED_SAVI))
    assert packaged.stage == "savi"
    for stage in ("savi", "world_model", "action_decoder"):
        shipped = config_value(stage, "policy")["savi"]
        packaged_values = {name: getattr(packaged.savi, name) for name in shipped}
        packaged_values = {name: list(v) if isinstance(v, tuple) else v for name, v in packaged_values.items()}
        assert packaged_values == shipped, stage
    assert packaged.savi.first_slots_from_pixels  # no simulator state at evaluation


def test_the_packaged_savi_binds_the_blocks_of_held_out_scenes(tmp_path):
    metrics = savi_report(str(PACKAGED_SAVI), tmp_path / "report", episodes=2, num_frames=20, picture_rows=1)
    # make recipe measured FG-ARI 0.848 over 10 episodes of 100 frames; slots that miss the blocks score about 0
    assert metrics["fg_ari"] > 0.7, metrics["fg_ari"]
    assert metrics["tracking_error"] < 0.05  # each block's slot stays on it (positions in image fractions)
    assert sorted(path.suffix for path in (tmp_path / "report").iterdir()) == [".gif", ".json", ".png"]  # made for it

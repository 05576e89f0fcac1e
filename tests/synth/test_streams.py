"""The data engine's random streams: one registry, no shared ids, the frozen splits' numbering kept."""

import numpy as np
import pytest

from datr_tools.errors import DatrInputError
from datr_tools.synth.streams import LEGACY_IDS, STREAMS, stream


def test_no_two_streams_share_an_id():
    assert len(set(STREAMS.values())) == len(STREAMS)


def test_streams_of_one_tree_draw_different_numbers():
    seed = 123456
    draws = {name: stream(name, seed, frame=0).random(4).tobytes() for name in STREAMS}
    draws["tree"] = np.random.default_rng(seed).random(4).tobytes()  # the generator's own stream
    assert len(set(draws.values())) == len(draws)


def test_frames_draw_their_own_numbers():
    assert stream("stereo_noise", 5, frame=0).random() != stream("stereo_noise", 5, frame=1).random()


def test_legacy_numbering_is_the_old_hand_numbering():
    # the frozen splits were made with these seeds: [seed + 1000 * frame, id] and seed + frame
    seed = 4242
    assert stream("stereo_realism", seed, frame=2, numbering="legacy").random() == (
        np.random.default_rng([seed + 2000, 7]).random()
    )
    assert (
        stream("sensor_noise", seed, frame=3, numbering="legacy").random() == np.random.default_rng(seed + 3).random()
    )
    assert stream("scene_layout", seed, numbering="legacy").random() == np.random.default_rng([seed, 7]).random()
    assert set(LEGACY_IDS) <= set(STREAMS)


def test_unknown_stream_or_numbering_is_refused():
    with pytest.raises(DatrInputError, match="unknown random stream"):
        stream("wind", 1)
    with pytest.raises(DatrInputError, match="numbering"):
        stream("scene_layout", 1, numbering="v0")


# The frozen splits' first tree at 0.1 scale, two frames, no shadows, as made before the stream
# registry (commit 7c5bad9): the decoded rgb, depth and labels images of both frames.
FROZEN_FRAMES_SHA256 = {
    "val": "976ac6e043d30009eee0395104f17d2613b2e3c8cd8c76340a343b7a72e4c285",
    "val2": "704f69bf84d3d2a8cd60278b4751b7513c0c7353d293dcdfd76a5c09bc84b5d6",
}


@pytest.mark.parametrize("split", sorted(FROZEN_FRAMES_SHA256))
def test_frozen_splits_keep_their_frames(tmp_path, split):
    import hashlib
    from dataclasses import replace

    import cv2

    from datr_tools.synth.dataset import SynthConfig, synthesize

    config = replace(SynthConfig(shadows=False, frames=2), capture=replace(SynthConfig().capture, resolution_scale=0.1))
    (tree,) = synthesize(tmp_path, 1, 0, config, split=split)
    digest = hashlib.sha256()
    for path in sorted((tree / "frames").glob("*.png")):
        digest.update(np.ascontiguousarray(cv2.imread(str(path), cv2.IMREAD_UNCHANGED)).tobytes())
    assert digest.hexdigest() == FROZEN_FRAMES_SHA256[split]

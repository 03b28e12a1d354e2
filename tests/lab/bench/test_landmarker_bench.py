"""The landmarker bench's preparation figure: timed as the analyzer pays it, and every frame's image
still handed on for the landmarker's own timing."""

import numpy as np

from lab.bench.landmarker import time_prepare


def test_time_prepare_gives_a_time_and_one_landmarker_input_per_frame_in_order():
    frames = [np.zeros((48, 64, 3), np.uint8) for _ in range(3)]
    for frame, level in zip(frames, (10, 120, 250)):
        frame[..., 0] = level  # blue, in OpenCV's order
    ms, images = time_prepare(frames)
    assert ms >= 0.0
    assert [image.size for image in images] == [(64, 48)] * 3
    # BGR became RGB and each image is its own frame's (not the last one made, nor a shared buffer)
    assert [image.image.numpy_view()[0, 0].tolist() for image in images] == [[0, 0, 10], [0, 0, 120], [0, 0, 250]]

"""scipy's gaussian_filter as skimage's gaussian(channel_axis=2, preserve_range=True) calls it
(sigma 0 on the channel axis, mode 'nearest', truncate 4) on a small random RGB8 image, for the
twin of `kernels::preprocess::crop_boxes_antialias`. Run with numpy, scipy, safetensors:
    python make_fixture.py   → gaussian_filter.safetensors"""
import numpy as np
import scipy
import scipy.ndimage
from safetensors.numpy import save_file

rng = np.random.default_rng(3)
img = rng.integers(0, 256, size=(13, 17, 3)).astype(np.uint8)
out = {"image": img.astype(np.float32)}
for sigma in [0.1, 0.3, 0.9, 2.5]:
    b = scipy.ndimage.gaussian_filter(img.astype(np.float64), sigma=(sigma, sigma, 0),
                                      mode="nearest", truncate=4.0)
    out[f"blur_{sigma}"] = b.astype(np.float32)
save_file(out, "gaussian_filter.safetensors",
          metadata={"provenance": f"scipy {scipy.__version__}, numpy {np.__version__}"})

"""Masks and what published EC-fit's loader makes of them, for `kernels-tests/ecfit.rs`.

Writes our own VISOR-like masks (854×480; the hand mask with soft anti-aliased edges) and,
computed by OpenCV exactly as EC-fit's `load_hand_params` / `load_object_params` do, the masks
EC-fit compares against (912×512, the render size for a 456×256 frame): the object mask
resized, the hand mask resized to img_size, cropped to WiLoR's box ± box_size/4 and resized.
The expected masks are stored as 16-bit PNGs (value × 65535). The box is that of
`kernels-tests/pickles/wilor_output.pkl` (centre (210.5, 120.25), size 96, img_size 456×256).

Run from the repository root with numpy and opencv-python-headless:
    python kernels-tests/ecfit/make_fixture.py
"""
import os
import numpy as np
import cv2

HERE = os.path.dirname(os.path.abspath(__file__))
W, H = 854, 480
yy, xx = np.mgrid[0:H, 0:W]
# A hand blob with a soft edge, reaching well outside WiLoR's box (the crop must cut it).
d = np.hypot((xx - 400) / 1.3, yy - 230)
hand = np.clip((120 - d) / 4.0, 0, 1)
obj = ((np.abs(xx - 520) < 70) & (np.abs(yy - 250) < 90)).astype(np.float64)
occ = ((np.abs(xx - 610) < 30) & (np.abs(yy - 180) < 40)).astype(np.float64)
u8 = lambda m: np.round(m * 255).astype(np.uint8)
# Colour PNGs whose channels differ: EC-fit reads channel 0 of OpenCV's BGR, the blue one.
for name, m in [("hand_mask.png", hand), ("object_mask.png", obj), ("occ_obj_mask.png", occ)]:
    bgr = np.stack([u8(m), u8(m) // 2, np.full_like(u8(m), 7)], axis=-1)
    cv2.imwrite(os.path.join(HERE, name), bgr)

img_size = (456, 256)
render = (2 * img_size[1], 2 * img_size[0])  # (h, w) as EC-fit's render_img_size
box_center, box_size = (210.5, 120.25), 96.0

def ecfit_hand(path):
    mask = cv2.imread(path) / 255.0
    mask = cv2.resize(mask, (int(img_size[0]), int(img_size[1])))
    hcx, hcy = box_center
    hl = box_size * 0.5
    x_min, y_min = max(0, int(hcx - hl * 0.5)), max(0, int(hcy - hl * 0.5))
    x_max, y_max = min(mask.shape[1], int(hcx + hl * 0.5)), min(mask.shape[0], int(hcy + hl * 0.5))
    new_mask = np.zeros_like(mask)
    new_mask[y_min:y_max, x_min:x_max, :] = mask[y_min:y_max, x_min:x_max, :]
    return cv2.resize(new_mask, (render[1], render[0]))[:, :, 0]

def ecfit_object(path):
    mask = cv2.imread(path) / 255.0
    return cv2.resize(mask, (render[1], render[0]))[:, :, 0]

for name, m in [("expected_hand_mask.png", ecfit_hand(os.path.join(HERE, "hand_mask.png"))),
                ("expected_object_mask.png", ecfit_object(os.path.join(HERE, "object_mask.png"))),
                ("expected_occ_obj_mask.png", ecfit_object(os.path.join(HERE, "occ_obj_mask.png")))]:
    cv2.imwrite(os.path.join(HERE, name), np.round(np.clip(m, 0, 1) * 65535).astype(np.uint16))
frame = np.zeros((img_size[1], img_size[0], 3), np.uint8)
frame[..., 1] = (np.arange(img_size[0]) % 256)[None, :]
cv2.imwrite(os.path.join(HERE, "frame_0000000042.jpg"), frame)
print("written to", HERE)

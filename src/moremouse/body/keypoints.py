"""The 22-keypoint mouse skeleton shared by all body models (MAMMAL / DANNCE ``mouse22`` order)."""

MOUSE22_NAMES = (
    "left_ear_tip", "right_ear_tip", "nose", "neck", "body_middle", "tail_root", "tail_middle", "tail_end",
    "left_paw", "left_paw_end", "left_elbow", "left_shoulder",
    "right_paw", "right_paw_end", "right_elbow", "right_shoulder",
    "left_foot", "left_knee", "left_hip", "right_foot", "right_knee", "right_hip",
)

#: keypoint pairs forming the drawn skeleton (indices into MOUSE22_NAMES)
MOUSE22_BONES = (
    (0, 2), (1, 2), (2, 3), (3, 4), (4, 5), (5, 6), (6, 7),
    (8, 9), (9, 10), (10, 11), (11, 3), (12, 13), (13, 14), (14, 15), (15, 3),
    (16, 17), (17, 18), (18, 5), (19, 20), (20, 21), (21, 5),
)

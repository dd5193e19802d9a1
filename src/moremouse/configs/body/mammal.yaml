# MAMMAL articulated mouse (140 joints); model_dir null = shared assets mammal_mouse/.
name: mammal
model_dir: null
drop_mouth_interior: true   # teeth/tongue removed, as in MoReMouse: 13060 vertices here (body 12878 + two
                            # 91-vertex eyeballs); the paper reports 13059. Its one-vertex difference is
                            # unexplained: after the removal no vertex is unreferenced or duplicated, so
                            # no rule we know drops exactly one more (the paper's model files may differ)
texture_path: null          # null = procedural dark-fur texture; `real` = the texture baked from real
                            # markerless_mouse_1 frames in MAMMAL's UV layout, read from the assets folder
                            # (body.texture_path=real); or the path of an image in MAMMAL's UV layout
texture_rows: null          # v_up (row 0 = v 1, OBJ convention) | v_down (row 0 = v 0); null = the named
                            # texture's own order (`real` is v_down), v_up for a path

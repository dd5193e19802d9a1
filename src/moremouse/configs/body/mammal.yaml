# MAMMAL articulated mouse (140 joints); model_dir null = shared assets mammal_mouse/.
name: mammal
model_dir: null
drop_mouth_interior: true   # 13060 vertices as in MoReMouse (teeth/tongue removed)
texture_path: null          # null = procedural dark-fur texture

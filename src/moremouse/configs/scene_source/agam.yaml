# @package data.generation.source
# The dense-view dataset rendered by a trained AGAM avatar (scene_source key `agam`, moremouse.avatar.source)
# instead of the textured mesh: `scene_source=agam data.generation.source.ckpt=RUN/checkpoints/last.ckpt`.
# Merged over the data config's source node, so background / center / color_mapping keep their values
# (tiny: centroid, paper: origin). The body config must be the one the avatar was trained on.
name: agam
ckpt: null            # an `agam` training checkpoint (moremouse-train experiment=agam -> RUN/checkpoints/last.ckpt);
                      # its sha256 is recorded as ckpt_sha256 and hashed into the dataset folder name
views_per_call: 8     # ours: views splatted per call (memory bound of the torch splatter at 800²)

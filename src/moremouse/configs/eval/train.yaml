# moremouse-train's final evaluation: eval/default.yaml with the input controls for the final stage only.
defaults:
  - default
control_methods: [moremouse] # the final stage (with two stages the stage-1 NeRF row, moremouse_nerf, is
                             # scored without them: the controls of a second learned method tripled its cost)

# moremouse-train's final evaluation: eval/default.yaml with the input controls for the final stage and
# the retrieval reference only.
defaults:
  - default
control_methods: [moremouse, retrieval] # the final stage and the retrieval reference (with two stages the
                             # stage-1 NeRF row, moremouse_nerf, is scored without them: the controls of a second
                             # learned method tripled its cost)

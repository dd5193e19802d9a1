# Where runs, caches and real assets live. Every path can be overridden on the command line.
# Runs: ./outputs/<task>/<timestamp> (the Hydra run dir). Caches: a user cache dir, never beside an asset.
root_dir: ${oc.env:PWD,.}
output_dir: ${hydra:runtime.output_dir}
cache_dir: ${oc.env:MOREMOUSE_CACHE,${oc.env:HOME}/.cache/moremouse}
data_dir: ${paths.cache_dir}/data
# Real assets (../shared/assets in development); null = look for shared/assets above the cwd.
assets_dir: ${oc.env:MOREMOUSE_ASSETS,null}

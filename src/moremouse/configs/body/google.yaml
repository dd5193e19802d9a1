# Google mouse-pose-analysis rigged mesh (18 joints); model_dir null = shared assets.
name: google
model_dir: null

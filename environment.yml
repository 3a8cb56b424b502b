# Conda environment for dgmap (the Makefile's .venv is the tested route; this mirrors its pins).
name: dgmap
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - torch==2.13.0
      - numpy==2.4.6
      - pybullet==3.2.7
      - numba==0.68.1
      - matplotlib==3.11.2
      - rerun-sdk==0.41.0
      - papermill==2.7.0
      - jupytext==1.19.8
      - ipykernel==7.4.0
      - ipywidgets==8.1.9
      - jupyterlab==4.6.6
      - tqdm==4.70.1
      - zarr==3.1.6
      - diffusers==0.42.1
      - safetensors==0.8.0
      - toppra==0.6.10
      - pytest==9.2.0
      - -e .

# Conda mirror of requirements.txt (same pins). `make` uses a virtualenv instead:
#   conda env create -f environment.yml && conda activate uarl && pip install --no-deps -e .
name: uarl
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - torch==2.13.0
      - gymnasium==1.4.0
      - highway-env==1.12.1
      - stable-baselines3==2.9.2
      - numpy==2.4.6
      - pandas==3.1.2
      - matplotlib==3.11.2
      - tqdm==4.70.1
      - pyyaml==6.0.3
      - papermill==2.7.0
      - jupytext==1.19.6
      - ipykernel==7.4.0
      - nbformat==5.11.1
      - nbconvert==7.18.0
      - pytest==9.2.0
      - pytest-xdist==3.8.0
      - pydantic==2.14.3
      - scikit-learn==1.9.1
      - scipy==1.17.1
      - ray==2.61.0
      - pyarrow==26.0.1
      - psutil==7.2.2
      - minari==0.5.4

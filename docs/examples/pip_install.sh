pip install .             # the package and what running needs
pip install '.[plots]'    # with the figures

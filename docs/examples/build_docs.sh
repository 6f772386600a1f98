python -m sphinx -W -b html docs docs/_build/html   # then open docs/_build/html/index.html

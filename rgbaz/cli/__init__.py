"""The click front end of rgbaz (installed as ``rgbaz.cli``).

Each command module parses its arguments, calls one library function and
writes the result; no image maths lives here.
"""

"""The 2007 MATLAB script's own numbers and its MATLAB-exact LoG edges."""

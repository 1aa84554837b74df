"""SAGA: whole-body grasp and motion synthesis on the Anny body model. Pure torch and numpy."""

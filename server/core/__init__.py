"""Pure math shared by the renderer and its tests (numpy only, no GL): cameras and transfer functions."""

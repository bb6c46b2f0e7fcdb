"""Writing ``generated/<model>/``: the workspace of a derivation, which Functions go to which
group, the C text as it is kept, the kernels file, and the committed models."""

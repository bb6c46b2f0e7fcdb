"""Chapter 6: the master–slave model, the regression and likelihood of the slave's PD gains."""

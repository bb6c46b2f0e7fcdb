"""`itogen reproduce`: the report document, the steps that write it, the inventory of thesis
results and the summary.
"""

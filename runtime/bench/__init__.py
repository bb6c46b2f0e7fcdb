"""`itogen bench`: speed, memory and scaling measurements and the report's performance section.
"""

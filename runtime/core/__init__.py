"""The core every capability uses: loading generated code (:mod:`.loader`), fast calls, campaigns,
scenarios, records, errors, progress, the shared figure setup.
"""

"""The study (``cpt study``): ``parts`` (the plan and what each part adds to its summary),
``figures`` (the study's figures), ``tables`` (tables.md and the generated blocks of the report).
"""

"""A Track-Out method that exists only in the tests, registered through the entry point group
``cpt_vtf.methods`` by the ``cpt_test_methods-0.1.dist-info`` beside it (put ``tests/plugins`` on
``sys.path`` / ``PYTHONPATH`` and ``importlib.metadata`` finds it, in this process and in any
service process)."""

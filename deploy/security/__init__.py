"""A secured bus: certificates, one user per role, least-privilege access control (``cpt security``)."""

"""A competition across machines: certificates, credentials and access control for Zenoh.

`fmrc secure init` (setup.py) writes the router's, the organiser's and each team's Zenoh
configuration; acl.py derives the access-control rules from the domains' protocol tables;
pki.py makes the CA and the certificates.  Nothing here imports zenoh: the bus opens the files.
"""

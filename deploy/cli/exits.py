"""Exit statuses shared by the commands that check and report (``soak``, ``fault run``).

0: every check ran and passed; 1 (``FAILED``): a check failed; 2: a usage error (``deploy.cli.fail``);
3 (``NOT_CHECKED``): none failed, but one was not checked (a soak too short for its progress window, a fault row
skipped where network namespaces cannot be made): never a pass.
"""

FAILED = 1
NOT_CHECKED = 3

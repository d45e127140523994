"""huggingface_hub 1.33's ``RepoCard.validate`` ignores ``HF_ENDPOINT``.

``DatasetCard.push_to_hub`` (called by LeRobot's ``push_to_hub``) first runs
``RepoCard.validate``, which posts to ``https://huggingface.co/api/validate-yaml`` whatever
``HF_ENDPOINT`` says: behind another endpoint (a mirror, a self-hosted hub, the tests' loopback
hub) that request leaves for huggingface.co, or fails where it cannot. The card is validated at
the endpoint anyway: ``create_commit`` posts README.md to ``{HF_ENDPOINT}/api/validate-yaml``
before committing it. So, with a non-default endpoint only, the hard-coded check is skipped for
the duration of the push.

Checked against (tests/test_compat.py): the hard-coded URL in ``RepoCard.validate``'s source.
"""

from __future__ import annotations

import contextlib

CHECKED_HUGGINGFACE_HUB_VERSIONS = ("1.33.0",)
HARD_CODED_URL = "https://huggingface.co/api/validate-yaml"  # in RepoCard.validate


@contextlib.contextmanager
def card_validated_at_endpoint():
    """Within: ``DatasetCard.validate`` is a no-op when ``HF_ENDPOINT`` is not the default."""
    from huggingface_hub import DatasetCard, constants

    default = getattr(constants, "_HF_DEFAULT_ENDPOINT", "https://huggingface.co")
    if constants.ENDPOINT.rstrip("/") == default:
        yield
        return
    own = DatasetCard.__dict__.get("validate")
    DatasetCard.validate = lambda self, repo_type=None: None
    try:
        yield
    finally:
        if own is None:
            del DatasetCard.validate
        else:
            DatasetCard.validate = own

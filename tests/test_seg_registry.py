"""The model registry lists the ten networks of the paper's comparison, and rejects unknown names."""

import pytest

from ctem.errors import CtemError
from ctem.seg import models

PAPER_MODELS = {"dabnet", "dabnet-lite", "esnet", "espnetv2", "fast-scnn", "lednet", "contextnet", "edanet",
                "cgnet", "enet"}


def test_registry_lists_ten_models():
    names = models.names()
    assert len(names) == 10 and set(names) == PAPER_MODELS


def test_unknown_model_is_a_clear_error():
    with pytest.raises(CtemError, match="unknown model 'segformer'; known models: dabnet"):
        models.build("segformer", 6)

"""The configuration error and its small checks, as the readers under sim/ import them.

They live in `schema.errors` (the declarative configuration package); this module keeps
the older import path working for the readers that still use it.
"""

from schema.errors import ConfigError, YamlLoader, check_keys, non_negative, positive, read_yaml, real

__all__ = ["ConfigError", "YamlLoader", "check_keys", "non_negative", "positive", "read_yaml", "real"]

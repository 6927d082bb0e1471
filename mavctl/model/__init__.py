"""The user-settable model: the parameter schema (schema), the service settings record
(settings), the file loaders (loader, on tomlfile's plumbing) and the TOML writer (writer)."""

"""The user-settable model: airframe and gains files, the parameter schema, the loader."""

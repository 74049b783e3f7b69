//! CSV encodings of `docs/FIXED_POINT.md` ("Text encodings").

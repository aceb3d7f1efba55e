//! The glTF layer: reads animations from glTF documents and writes them back.

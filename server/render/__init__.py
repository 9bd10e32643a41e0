"""The only package that imports moderngl: the GL thread, context, programs, textures and renderer."""

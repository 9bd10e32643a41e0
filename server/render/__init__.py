"""The only package that imports moderngl. service.py is the API's one door; plan.py says what to draw
(GL-free), binding.py how (variant, uniforms, textures); the renderer, textures, bricks and programs run on
the GL thread (gl_thread.py). docs/architecture.md has the map."""

// Screen-space textured quad for the HUD and help text (rendered by Pillow into a texture).
#ifdef VERTEX
in vec2 corner;      // (+-1, +-1)
uniform vec4 rectangle;  // x0, y0, x1, y1 in normalised device coordinates
out vec2 v_uv;
void main() {
    vec2 t = 0.5 * corner + 0.5;
    v_uv = vec2(t.x, 1.0 - t.y);
    gl_Position = vec4(mix(rectangle.xy, rectangle.zw, t), 0.0, 1.0);
}
#endif
#ifdef FRAGMENT
in vec2 v_uv;
uniform sampler2D text;
out vec4 fragment;
void main() {
    fragment = texture(text, v_uv);
}
#endif

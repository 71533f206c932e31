// Soft ground shadows of spheres: a blurred disc per sphere, projected along the light onto the
// ground plane and drawn (MAX blend) into the top-down shadow texture the ground samples.
#ifdef VERTEX
in vec2 corner;
in vec3 center;
in float radius;
uniform vec4 ground;
uniform float ground_y;
uniform vec3 light_direction_world;
out vec2 v_corner;
out float v_strength;
void main() {
    float height = max(center.y - ground_y, 0.0);
    vec2 flat_xz = center.xz - light_direction_world.xz * (height / light_direction_world.y);
    // Higher spheres cast wider, fainter shadows (a penumbra that grows with distance).
    float spread = 1.3 * radius + 0.08 * height;
    v_corner = corner;
    v_strength = 0.65 / (1.0 + 0.5 * height);
    gl_Position = vec4((flat_xz + corner * spread - ground.xy) * ground.zw * 2.0 - 1.0, 0.0, 1.0);
}
#endif
#ifdef FRAGMENT
in vec2 v_corner;
in float v_strength;
out vec4 fragment;
void main() {
    float r2 = dot(v_corner, v_corner);
    if (r2 > 1.0) discard;
    fragment = vec4(v_strength * (1.0 - r2 * r2));
}
#endif

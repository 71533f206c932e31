// Capsules: one unit capsule mesh, instanced; each vertex is placed from p0, p1 and the radius.
#ifdef VERTEX
in vec2 ring;        // per vertex: unit circle coordinates around the axis
in float along;      // per vertex: hemisphere offset along the axis, in radii (<= 0 at p0, >= 0 at p1)
in float end;        // per vertex: 0 at p0's end, 1 at p1's end
in vec3 p0;          // per instance, m
in vec3 p1;          // per instance, m
in float radius;     // per instance, m
in vec3 color;       // per instance
uniform mat4 view;
uniform mat4 projection;
out vec3 v_normal;
out vec3 v_color;
void main() {
    vec3 axis = p1 - p0;
    float length_axis = length(axis);
    vec3 d = length_axis > 1e-9 ? axis / length_axis : vec3(0.0, 1.0, 0.0);
    vec3 helper = abs(d.y) < 0.9 ? vec3(0.0, 1.0, 0.0) : vec3(1.0, 0.0, 0.0);
    vec3 e1 = normalize(cross(d, helper));
    vec3 e2 = cross(d, e1);
    vec3 normal = ring.x * e1 + ring.y * e2 + along * d;
    vec3 world = mix(p0, p1, end) + radius * normal;
    v_color = color;
    vec4 position_view = view * vec4(world, 1.0);
    v_normal = mat3(view) * normal;
    gl_Position = projection * position_view;
}
#endif
#ifdef FRAGMENT
in vec3 v_normal;
in vec3 v_color;
out vec4 fragment;
void main() {
    // The line LOD (capsules thinner than a pixel) has no normal: draw it unlit.
    float normal_length = length(v_normal);
    fragment = normal_length < 0.5 ? vec4(v_color, 1.0)
                                   : vec4(shade(v_color, v_normal / normal_length), 1.0);
}
#endif

// Triangle meshes (the cloth): a dynamic vertex buffer rewritten in place each frame.
#ifdef VERTEX
in vec3 position;    // m
in vec3 normal;      // unit, or zero when the scene gave none
uniform mat4 view;
uniform mat4 projection;
out vec3 v_position;
out vec3 v_normal;
void main() {
    vec4 position_view = view * vec4(position, 1.0);
    v_position = position_view.xyz;
    v_normal = mat3(view) * normal;
    gl_Position = projection * position_view;
}
#endif
#ifdef FRAGMENT
in vec3 v_position;
in vec3 v_normal;
uniform int has_normals;
uniform int double_sided;
uniform vec3 color;
out vec4 fragment;
void main() {
    // Without vertex normals the face normal comes from screen-space derivatives (flat shading).
    vec3 normal = has_normals == 1 ? normalize(v_normal) : normalize(cross(dFdx(v_position), dFdy(v_position)));
    vec3 to_eye = normalize(-v_position);
    if (double_sided == 1 && dot(normal, to_eye) < 0.0) normal = -normal;
    vec3 albedo = gl_FrontFacing || double_sided == 0 ? color : 0.8 * color;
    fragment = vec4(shade(albedo, normal), 1.0);
}
#endif

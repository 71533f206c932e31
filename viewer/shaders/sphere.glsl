// Spheres as ray-cast impostors: one instanced quad per sphere, exact silhouette and depth.
#ifdef VERTEX
in vec2 corner;      // per vertex: (+-1, +-1)
in vec3 center;      // per instance, m
in float radius;     // per instance, m
in vec3 color;       // per instance
uniform mat4 view;
uniform mat4 projection;
out vec3 v_center;   // view space
out vec3 v_point;    // view space point on the quad
out float v_radius;
out vec3 v_color;
void main() {
    vec3 c = (view * vec4(center, 1.0)).xyz;
    float d2 = dot(c, c);
    // Quad in the plane of the centre, widened so the perspective silhouette always fits.
    float widen = 1.3 * sqrt(d2 / max(d2 - radius * radius, 1e-6));
    v_point = c + vec3(corner * radius * widen, 0.0);
    v_center = c;
    v_radius = radius;
    v_color = color;
    gl_Position = projection * vec4(v_point, 1.0);
}
#endif
#ifdef FRAGMENT
in vec3 v_center;
in vec3 v_point;
in float v_radius;
in vec3 v_color;
uniform mat4 projection;
out vec4 fragment;
void main() {
    vec3 direction = normalize(v_point);
    float b = dot(direction, v_center);
    float discriminant = b * b - dot(v_center, v_center) + v_radius * v_radius;
    if (discriminant < 0.0) discard;
    vec3 hit = (b - sqrt(discriminant)) * direction;
    vec3 normal = (hit - v_center) / v_radius;
    vec4 clip = projection * vec4(hit, 1.0);
    gl_FragDepth = 0.5 * clip.z / clip.w + 0.5;
    fragment = vec4(shade(v_color, normal, -direction), 1.0);
}
#endif

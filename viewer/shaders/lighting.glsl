// Shared by the lit programs: Blinn-Phong with one directional light and a hemisphere ambient.
uniform vec3 light_direction_view;  // unit vector towards the light, view space
uniform vec3 up_view;               // world +y in view space

vec3 shade(vec3 albedo, vec3 normal, vec3 to_eye) {
    float diffuse = max(dot(normal, light_direction_view), 0.0);
    vec3 halfway = normalize(light_direction_view + to_eye);
    float specular = diffuse > 0.0 ? pow(max(dot(normal, halfway), 0.0), 48.0) : 0.0;
    // Sky above, warm bounce light below: shapes read even where the sun does not reach.
    float sky = 0.5 + 0.5 * dot(normal, up_view);
    vec3 ambient = mix(vec3(0.16, 0.14, 0.12), vec3(0.34, 0.37, 0.42), sky);
    return albedo * (ambient + 0.8 * diffuse) + 0.3 * specular;
}

// Stand-ins for the UnityEngine types tools/clients/examples/unity uses: the example type-checks
// with Mono outside Unity (tests/apps/test_examples.py). Signatures only, no behaviour.
namespace UnityEngine {
  public class Object {}
  public class Component : Object {
    public Transform transform;
    public T GetComponent<T>() { return default(T); }
  }
  public class Behaviour : Component {}
  public class MonoBehaviour : Behaviour {}
  public struct Vector3 {
    public float x, y, z;
    public Vector3(float x, float y, float z) { this.x = x; this.y = y; this.z = z; }
  }
  public struct Quaternion {
    public float x, y, z, w;
    public Quaternion(float x, float y, float z, float w) { this.x = x; this.y = y; this.z = z; this.w = w; }
    public static Quaternion Inverse(Quaternion q) { return q; }
    public static Quaternion operator *(Quaternion a, Quaternion b) { return a; }
  }
  public class Transform : Component { public Quaternion rotation; public Vector3 position; }
  public class Animator : Behaviour { public Transform GetBoneTransform(HumanBodyBones b) { return null; } }
  public enum HumanBodyBones { Hips, LeftUpperLeg, RightUpperLeg, LeftLowerLeg, RightLowerLeg, LastBone }
}

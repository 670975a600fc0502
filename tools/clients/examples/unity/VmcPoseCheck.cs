// Test harness (not for Unity): parse datagram files with VmcPose.cs and print what a rig gets,
// one line per bone: "name px py pz | local qx qy qz qw | world qx qy qz qw".
using System;
using System.IO;
using Wiimocapd.Vmc;

public static class VmcPoseCheck
{
    public static int Main(string[] args)
    {
        var pose = new VmcPose();
        foreach (var path in args) pose.Add(Osc.Parse(File.ReadAllBytes(path)));
        Console.WriteLine($"tracking {pose.Tracking} time {pose.Time:R}");
        foreach (var kv in pose.Local)
        {
            var p = pose.Position[kv.Key];
            Console.WriteLine($"{kv.Key} {p[0]:R} {p[1]:R} {p[2]:R} | {kv.Value} | {pose.WorldDelta(kv.Key)}");
        }
        return 0;
    }
}

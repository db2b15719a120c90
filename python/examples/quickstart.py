"""The loop of docs/python.md: a stream of episodes, their arrays, a detector on each cloud, then eval's score."""
import lychee_sim

def my_detector(cloud):  # N×6 float32: x y z in the arm base frame (m), r g b in 0–1
    return lychee_sim.detect(cloud, "geometric")[:, :4]  # M×4: x y z score

for e in lychee_sim.stream(seed=7, count=4):  # generate --seed 7 --count 4, in memory
    found = my_detector(e.cloud)  # an empty cloud where the robot could not aim
    print(e.index, e.requested_level, e.aimed, e.cloud.shape, [v.depth_m.shape for v in e.views], len(found), "detections")
report = lychee_sim.evaluate(my_detector, scenes_per_level=2, progress=False)  # eval's scenes, matcher, cut test
print(report["detector"], "F1", round(report["overall"]["f1"], 3), "not aimed", report["aim"]["not_aimed"], "of", report["scenes"])

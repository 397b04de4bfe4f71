# Insulation design check of the CDPS joint (issue 6): axisymmetric model at the home pose.
# Every length/voltage/field carries its unit; `cdps-insulation` parses them to SI.
# Frames as in docs/model.md: z along the shafts, origin at the universal joint, lower platform's
# inner face at z = -separation/2 (= -d1), upper platform's inner face at +separation/2 (= +d2).

geometry:
  platform_radius: 74 mm          # paper, section 5.1 (steel platforms)
  platform_thickness: 5 mm        # ASSUMED: the paper neglects it (sections 2.1-2.2)
  platform_separation: 100 mm     # inner faces: d1 + d2 = 50 mm + 50 mm at home (docs/model.md)
  plate_radius: 74 mm             # ASSUMED: plates cover the platform faces exactly
  plate_thickness: 15 mm          # the prototype's plates (paper, Fig. 10); `sweep` overrides
  spring_mean_radius: 20 mm       # ASSUMED (not given): spring outer diameter 44 mm
  spring_wire_diameter: 4 mm      # ASSUMED (not given)

materials:
  plate_material: epoxy
  # ASSUMED: the paper does not state it. Unfilled cast epoxy at 50 Hz is 3.5-4.5
  # (typical datasheet values); 4.2 is mid-range. Change it for a filled resin (~4.5-6).
  plate_relative_permittivity: 4.2

electrical:
  applied_voltage: 35 kV
  # What `applied_voltage` is: rms (RMS potential of the energised platform to ground;
  # the paper's reading: it compares its fields with air's RMS strength), peak (crest
  # value of that potential), or line_to_line_rms (a 35 kV-class system's nominal
  # line-to-line RMS voltage; the platform then sits at V/sqrt(3) RMS to ground).
  voltage_meaning: rms
  energized_platform: upper       # upper | lower; the other platform is grounded (0 V)
  air_strength: 2.1 kV/mm         # dielectric strength of air, RMS (paper; ~3 kV/mm peak)
  air_strength_meaning: rms       # rms | peak

evaluation:
  # The field is reported along a line at `distance` from the insulating plate (paper: 10 mm):
  #   axial  - parallel to the joint axis, `distance` outside the plates' rim, spanning both
  #            platforms (the paper's "field line" of Figs. 8-9);
  #   radial - perpendicular to the axis, `distance` below the energised plate's free face.
  line: axial
  distance: 10 mm
  points: 401

sweep:
  plate_thickness: [5 mm, 10 mm, 15 mm]

solver:
  contour_spacing: 2 mm           # max contour-point spacing (thin bodies cap it further)
  assignment_factor: 1.0          # charge depth / local spacing (1.0 best at the sharp corners; see README)

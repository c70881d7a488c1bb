"""Link stiffness models: sections, beams (Euler-Bernoulli, Timoshenko), multi-beam links,
parallelograms and, with the optional extra ``fea``, FEA-based identification of a link's 6x6
compliance."""

<routes><route id="1" town="Town03"><waypoint x="nan" y="0"/></route></routes>
